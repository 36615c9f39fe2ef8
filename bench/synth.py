"""Rendering throughput of the synthetic rig (image pairs a second), both presets.

Renders frames in memory (no PNG, no disk) on one core and on every core, then the PNG
encoding that `flapscope synth campaign` adds, and calibration pairs. Prints figures only.
"""

from __future__ import annotations

import multiprocessing
import time
from typing import Any

from flapscope.synth import SyntheticRig
from flapscope.synth.campaign import default_workers, encode_png

_RIG: dict[str, Any] = {}


def _init(name: str) -> None:
    _RIG["rig"] = SyntheticRig.from_preset(name, seed=0)
    _RIG["rig"].sky()


def _render(key: tuple[int, int, int]) -> int:
    rig: SyntheticRig = _RIG["rig"]
    state_index, rev, az = key
    frame = rig.render_frame(rig.states[state_index], rev, az, glints=1)
    return int(frame.left.size)


def _keys(rig: SyntheticRig, n: int) -> list[tuple[int, int, int]]:
    n_states = len(rig.states)
    return [(k % n_states, k // 18, k % 18) for k in range(n)]


def bench_preset(name: str, *, frames: int) -> None:
    _init(name)
    rig: SyntheticRig = _RIG["rig"]
    w, h = rig.rig.image_size
    keys = _keys(rig, frames)
    _render(keys[0])  # warm up
    t0 = time.perf_counter()
    for k in keys:
        _render(k)
    one = frames / (time.perf_counter() - t0)
    workers = default_workers()
    ctx = multiprocessing.get_context(
        "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    )
    many_keys = _keys(rig, frames * workers)
    with ctx.Pool(workers, initializer=_init, initargs=(name,)) as pool:
        pool.map(_render, many_keys[:workers])  # warm up every worker
        t0 = time.perf_counter()
        pool.map(_render, many_keys, chunksize=1)
        many = len(many_keys) / (time.perf_counter() - t0)
    frame = rig.render_frame(rig.states[1], 0, 0)
    t0 = time.perf_counter()
    for _ in range(4):
        encode_png(frame.left)
        encode_png(frame.right)
    png = 4 / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    rig.render_calibration_pair(0)
    rig.render_calibration_pair(1)
    cal = 2 / (time.perf_counter() - t0)
    print(
        f"{name:>5} {w}x{h}: render {one:5.2f} pairs/s on 1 core, {many:5.2f} pairs/s on {workers} cores; "
        f"PNG encoding {png:5.2f} pairs/s a core; calibration pairs {cal:4.2f}/s a core"
    )


def main() -> None:
    print("synthetic rig, frames rendered in memory (glints 1 an image, noise and blur on)")
    bench_preset("small", frames=12)
    bench_preset("paper", frames=6)


if __name__ == "__main__":
    main()
