"""The benchmarks' campaigns: the paper preset rendered once into var/bench/, and its copy in
uncompressed TIFF (the same pixels), both with the rig's true calibration so that a run
measures processing, not the calibration solve."""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import time
from pathlib import Path

import cv2
import numpy as np

from flapscope.synth.campaign import write_campaign

BENCH = Path("var/bench")


def revolutions() -> int:
    """FLAPSCOPE_BENCH_REVOLUTIONS (default 3): the sample's revolutions a session."""
    return int(os.environ.get("FLAPSCOPE_BENCH_REVOLUTIONS", "3"))


def _solved(root: Path) -> None:
    spec = json.loads((root / "campaign.json").read_text())
    spec["calibration"] = "calibration.json"
    (root / "campaign.json").write_text(json.dumps(spec, indent=2) + "\n")


def paper_png(revs: int) -> Path:
    """The paper campaign (15 states, 2048 x 2048 PNG) at ``revs`` revolutions, rendered once."""
    root = BENCH / f"paper-r{revs}"
    if (root / "campaign.json").is_file():
        _solved(root)
        return root
    if root.exists():
        shutil.rmtree(root)
    print(f"rendering the paper campaign at {revs} revolutions into {root} (once) ...", flush=True)
    t0 = time.perf_counter()
    write_campaign(root, preset="paper", revolutions=revs, seed=0, workers=None, progress=True)
    _solved(root)
    print(f"  rendered in {time.perf_counter() - t0:.0f} s", flush=True)
    return root


def _to_tiff(job: tuple[str, str]) -> None:
    src, dst = job
    img = cv2.imread(src, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE)
    ok, buf = cv2.imencode(".tif", img, [cv2.IMWRITE_TIFF_COMPRESSION, 1])  # 1: no compression
    if not ok:
        raise OSError(f"{src}: could not be written as TIFF")
    Path(dst).write_bytes(np.asarray(buf).tobytes())


def tiff_copy(png: Path) -> Path:
    """``png``'s campaign with every session image as uncompressed TIFF, made once."""
    root = png.with_name(png.name + "-tiff")
    if (root / "campaign.json").is_file():
        return root
    if root.exists():
        shutil.rmtree(root)
    print(f"writing {root}: the same campaign as uncompressed TIFF (once) ...", flush=True)
    tmp = root.with_name(root.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    jobs: list[tuple[str, str]] = []
    for name in ("campaign.json", "calibration.json"):
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(png / name, tmp / name)
    for sdir in sorted((png / "sessions").iterdir()):
        spec = json.loads((sdir / "session.json").read_text())
        out = tmp / "sessions" / sdir.name
        for side in ("left", "right"):
            (out / side).mkdir(parents=True, exist_ok=True)
        for f in spec["frames"]:
            for side in ("left", "right"):
                tif = f[side].rsplit(".", 1)[0] + ".tif"
                jobs.append((str(sdir / f[side]), str(out / tif)))
                f[side] = tif
        (out / "session.json").write_text(json.dumps(spec, indent=2) + "\n")
    with multiprocessing.get_context("spawn").Pool(os.cpu_count() or 1) as pool:
        pool.map(_to_tiff, jobs, chunksize=16)
    tmp.rename(root)
    return root
