"""Marker detection, matching and triangulation: speed on one core and accuracy against truth.

Renders paper-preset stereo frames (2048 x 2048) into memory, then measures, in one run:
stereo pairs a second on one core for our detection + matching + triangulation; the same
with cv2.SimpleBlobDetector and cv2.HoughCircles doing the detection; each detector's
centre RMS against the rig's truth (area centroids); the estimators of
flapscope.vision.centres compared; what the perspective-bias correction buys; 3D errors of
both triangulations; the cost of decoding a frame from PNG and from uncompressed TIFF.

Times are the best of several runs (other processes share the machine: the load average
is printed with them). ``python -m bench detect`` runs it alone.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from flapscope.synth import SyntheticRig  # noqa: E402
from flapscope.vision.bias import correct_bias  # noqa: E402
from flapscope.vision.centres import METHODS, estimate_centres, extract_windows  # noqa: E402
from flapscope.vision.markers import Detections, detect_markers  # noqa: E402
from flapscope.vision.measure import (  # noqa: E402
    MeasureOptions,
    StereoRig,
    measure_detections,
    measure_pair,
    refine_with_bias,
)
from flapscope.vision.standard_part import (  # noqa: E402
    StandardPartSettings,
    angle_check,
    format_angle_table,
    format_table,
    standard_part_table,
)

N_FRAMES = 6


def _best(fn: Callable[[], object], *, repeats: int = 5, number: int = 1) -> float:
    """Best CPU seconds of this process per call of ``fn`` over ``repeats`` runs of ``number`` calls.

    CPU time, not wall time: with one thread that is the cost on one core, and it does not
    count the time other processes of a shared machine hold the core.
    """
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(number):
            fn()
        best = min(best, (time.process_time() - t0) / number)
    return float(best)


def _wall(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _reference_op_us() -> float:
    """Microseconds of a fixed small NumPy operation: 4.2 us on this machine when idle."""
    a = np.ones((17, 36, 36))
    return 1e6 * _best(lambda: a * a, repeats=5, number=2000)


def _rms(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if len(err) else float("nan")


def _match_truth(centres: np.ndarray, truth: np.ndarray, tol: float = 2.0) -> np.ndarray:
    """Errors (K, 2) of detections within ``tol`` px of a true centre."""
    if len(centres) == 0:
        return np.zeros((0, 2))
    d = np.hypot(*(centres[:, None, :] - truth[None, :, :]).transpose(2, 0, 1))
    j = d.argmin(axis=1)
    ok = d[np.arange(len(centres)), j] < tol
    return np.asarray(centres[ok] - truth[j[ok]])


def _blob_detector() -> cv2.SimpleBlobDetector:
    """OpenCV's defaults (thresholds 50 to 220 in steps of 10), set for bright 20 px disks."""
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor = True
    p.blobColor = 255
    p.filterByArea = True
    p.minArea, p.maxArea = 60.0, 1200.0
    p.filterByCircularity = True
    p.minCircularity = 0.7
    p.filterByInertia = False
    p.filterByConvexity = False
    return cv2.SimpleBlobDetector_create(p)


def _as_detections(centres: np.ndarray) -> Detections:
    n = len(centres)
    c = np.asarray(centres, dtype=np.float64).reshape(n, 2)
    return Detections(c, np.full((n, 2), 20.0), np.zeros(n), np.full(n, 190.0), np.zeros(n), np.full(n, 0.05))


def _blob_centres(det: cv2.SimpleBlobDetector, img: np.ndarray) -> np.ndarray:
    return np.array([k.pt for k in det.detect(img)], dtype=np.float64).reshape(-1, 2)


def _hough_centres(img: np.ndarray) -> np.ndarray:
    c = cv2.HoughCircles(
        img, cv2.HOUGH_GRADIENT_ALT, dp=1.0, minDist=15, param1=150, param2=0.8, minRadius=6, maxRadius=14
    )
    return np.zeros((0, 2)) if c is None else np.asarray(c[0, :, :2], dtype=np.float64)


def main() -> None:
    cv2.setNumThreads(1)
    rig = SyntheticRig.from_preset("paper", seed=0)
    sr = StereoRig.from_calibration(rig.calibration)
    state = rig.states[6]
    t0 = time.perf_counter()
    frames = [rig.render_frame(state, 0, az) for az in np.linspace(0, 17, N_FRAMES).astype(int)]
    print(f"rendered {N_FRAMES} paper-preset pairs (2048 x 2048) in {time.perf_counter() - t0:.1f} s")
    print(
        f"load average before timing: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; cv2 threads 1; "
        f"reference NumPy op {_reference_op_us():.1f} us (4.2 us idle): times below are CPU times"
    )

    # -- our pipeline: speed -------------------------------------------------------------
    def ours_all() -> None:
        for f in frames:
            measure_pair(f.left, f.right, sr)

    t_pair = _best(ours_all, repeats=7) / N_FRAMES
    t_wall = min(_wall(ours_all) for _ in range(5)) / N_FRAMES
    t_det = _best(lambda: [detect_markers(f.left) for f in frames], repeats=7) / N_FRAMES
    print(
        f"ours: {1.0 / t_pair:7.1f} pairs/s on one core ({1e3 * t_pair:.2f} ms CPU a pair, "
        f"{1e3 * t_wall:.2f} ms wall; detection {1e3 * t_det:.2f} ms an image)"
    )

    # -- accuracy of ours, SimpleBlobDetector, HoughCircles --------------------------------
    blob = _blob_detector()
    errs: dict[str, list[np.ndarray]] = {"ours": [], "blob": [], "hough": []}
    counts: dict[str, int] = {"ours": 0, "blob": 0, "hough": 0}
    n_true = 0
    for f in frames:
        for side in ("left", "right"):
            img = getattr(f, side)
            truth = getattr(f.truth, f"centroid_{side}")[getattr(f.truth, f"visible_{side}")]
            n_true += len(truth)
            for name, cen in (
                ("ours", detect_markers(img).centres),
                ("blob", _blob_centres(blob, img)),
                ("hough", _hough_centres(img)),
            ):
                e = _match_truth(cen, truth)
                errs[name].append(e)
                counts[name] += len(e)

    def pairs_with(detect: Callable[[np.ndarray], np.ndarray]) -> Callable[[], None]:
        def run() -> None:
            for f in frames:
                dl, dr = _as_detections(detect(f.left)), _as_detections(detect(f.right))
                measure_detections(dl, dr, sr)

        return run

    t_blob = _best(pairs_with(lambda im: _blob_centres(blob, im)), repeats=3) / N_FRAMES
    t_hough = _best(pairs_with(_hough_centres), repeats=2) / N_FRAMES
    print("detector          pairs/s   ms/pair  centre RMS px  found/true")
    for name, t in (("ours", t_pair), ("SimpleBlob", t_blob), ("HoughCircles", t_hough)):
        key = {"ours": "ours", "SimpleBlob": "blob", "HoughCircles": "hough"}[name]
        rms = _rms(np.concatenate(errs[key]))
        print(f"{name:<16} {1.0 / t:8.1f} {1e3 * t:9.2f} {rms:14.4f}  {counts[key]}/{n_true}")
    print(f"ours against SimpleBlobDetector: {t_blob / t_pair:.1f} x the throughput")

    # -- centre estimators compared (windows around the true centroids) -------------------
    wins, origins, truth_all = [], [], []
    rng = np.random.default_rng(0)
    for f in frames:
        for side in ("left", "right"):
            t = getattr(f.truth, f"centroid_{side}")[getattr(f.truth, f"visible_{side}")]
            w, o, inside = extract_windows(getattr(f, side), t + rng.uniform(-2, 2, t.shape), 32)
            wins.append(w[inside])
            origins.append(o[inside])
            truth_all.append(t[inside])
    win, org, tru = np.concatenate(wins), np.concatenate(origins), np.concatenate(truth_all)
    print(f"estimator         centre RMS px  max px   us/marker   ({len(tru)} markers)")
    for method in METHODS:
        est = estimate_centres(win, org, method=method)
        e = est.centres[est.ok] - tru[est.ok]
        t = _best(lambda m=method: estimate_centres(win, org, method=m), repeats=3) / len(tru)  # type: ignore[misc]
        print(f"{method:<16} {_rms(e):14.4f} {np.abs(e).max():7.4f} {1e6 * t:10.1f}")

    # -- perspective bias: 2D and 3D --------------------------------------------------------
    before2, after2, before3, after3 = [], [], [], []
    tri: dict[str, list[np.ndarray]] = {"points": [], "q": []}
    for f in frames:
        tr = f.truth
        for side, cam in (("left", sr.left), ("right", sr.right)):
            det = detect_markers(getattr(f, side))
            uv = getattr(tr, f"uv_{side}")
            d = np.hypot(*(det.centres[:, None, :] - uv[None, :, :]).transpose(2, 0, 1))
            j = d.argmin(axis=1)
            fixed = correct_bias(det.centres, cam, tr.centre_rig_mm[j], tr.normal_rig[j], tr.diameter_mm[j])
            before2.append(det.centres - uv[j])
            after2.append(fixed - uv[j])
        for method in ("points", "q"):
            fm = measure_pair(f.left, f.right, sr, options=MeasureOptions(triangulation=method))  # type: ignore[arg-type]
            d3 = np.linalg.norm(fm.xyz_rig_mm[:, None, :] - tr.centre_rig_mm[None], axis=2)
            j = d3.argmin(axis=1)
            fb = refine_with_bias(fm, tr.normal_rig.mean(axis=0), 44.0, sr, method=method)  # type: ignore[arg-type]
            tri[method].append(fb.xyz_rig_mm - tr.centre_rig_mm[j])
            if method == "points":
                before3.append(fm.xyz_rig_mm - tr.centre_rig_mm[j])
                after3.append(fb.xyz_rig_mm - tr.centre_rig_mm[j])
    b2, a2 = np.concatenate(before2), np.concatenate(after2)
    print(
        f"perspective bias: centre RMS against the projected true centre {_rms(b2):.4f} px -> {_rms(a2):.4f} px"
    )
    b3, a3 = np.concatenate(before3), np.concatenate(after3)
    print(
        f"                  3D RMS {_rms(b3):.3f} mm -> {_rms(a3):.3f} mm; mean depth error "
        f"{b3[:, 2].mean():+.3f} mm -> {a3[:, 2].mean():+.3f} mm"
    )
    for method, e in tri.items():
        e3 = np.concatenate(e)
        print(
            f"triangulation {method:<6}: 3D RMS {_rms(e3):.3f} mm, per axis RMS "
            f"{np.sqrt(np.mean(e3**2, axis=0)).round(3)} mm, max {np.linalg.norm(e3, axis=1).max():.3f} mm "
            f"({len(e3)} points, bias-corrected)"
        )

    # -- the paper's Table 2 on the rig's true calibration ----------------------------------
    t0 = time.perf_counter()
    table = standard_part_table(rig.calibration, settings=StandardPartSettings(repeats=50), seed=0)
    print(f"standard-part test (paper Table 2), 50 repeats a row, {time.perf_counter() - t0:.1f} s:")
    print(format_table(table))
    t0 = time.perf_counter()
    angles = angle_check(rig.calibration, settings=StandardPartSettings(repeats=50), seed=0)
    print(
        f"standard-part angle check (a tilted plate, 65 mm pair), 50 repeats a tilt, {time.perf_counter() - t0:.1f} s:"
    )
    print(format_angle_table(angles))

    # -- decoding ----------------------------------------------------------------------------
    img = frames[0].left
    ok_p, png = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    ok_t, tif = cv2.imencode(".tiff", img, [cv2.IMWRITE_TIFF_COMPRESSION, 1])
    if ok_p and ok_t:
        t_png = _best(lambda: cv2.imdecode(png, cv2.IMREAD_GRAYSCALE), repeats=5, number=3)
        t_tif = _best(lambda: cv2.imdecode(tif, cv2.IMREAD_GRAYSCALE), repeats=5, number=3)
        print(
            f"decode a 2048 x 2048 frame: PNG {1e3 * t_png:.2f} ms ({png.size / 1e6:.2f} MB), "
            f"uncompressed TIFF {1e3 * t_tif:.2f} ms ({tif.size / 1e6:.2f} MB)"
        )
    print(
        f"load average after timing: {os.getloadavg()[0]:.2f}; reference NumPy op {_reference_op_us():.1f} us"
    )


if __name__ == "__main__":
    main()
