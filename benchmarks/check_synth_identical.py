"""Does this checkout's scene generator give the frames of another revision's?

    .venv/bin/python benchmarks/check_synth_identical.py --against f2db307d [--frames 24]

Renders the same sequences with this checkout's generator and with the one of git
revision ``REV`` (loaded in the same process, see ``bench_synth.py --against``): 10
highway seeds of the varied world, five mixes of conditions, the plain world and gem.
Prints per sequence the largest and mean absolute difference of the frames (grey levels)
and whether masks, labels and the ego / road areas are equal; exits 1 if anything differs.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np
from bench_synth import _load_revision

CASES = [("highway", s, None, None, 1) for s in (0, 1, 2, 3, 4, 5, 6, 7, 11, 23)] + [
    ("highway", 3, "shadow,vehicles", None, 4),
    ("highway", 8, "snow", None, 4),
    ("highway", 9, "rain,gaussian_noise,salt_pepper", None, 4),
    ("highway", 10, "worn,dim,motion_blur", None, 4),
    ("highway", 12, "bright,shadow:0.5", None, 4),
    ("highway", 1, None, "plain", 4),
    ("gem", 1, None, None, 4),
    ("gem", 2, "snow,shadow:0.7", None, 4),
]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--against", metavar="REV", required=True)
    p.add_argument("--frames", type=int, default=24,
                   help="frames per varied-world seed (a quarter for the other cases)")
    a = p.parse_args(argv)
    from synthetic_data import render_sequence
    all_same = True
    with tempfile.TemporaryDirectory() as tmp:
        old = _load_revision(a.against, tmp)
        for scenario, seed, cond, world, div in CASES:
            n = max(1, a.frames // div)
            new_f = list(render_sequence(scenario, n, seed, cond, world=world))
            old_f = list(old.render_sequence(scenario, n, seed, cond, world=world))
            d = [np.abs(x.rgb.astype(np.int16) - y.rgb.astype(np.int16))
                 for x, y in zip(new_f, old_f, strict=True)]
            masks = sum(np.array_equal(x.mask, y.mask) for x, y in zip(new_f, old_f,
                                                                        strict=True))
            labels = sum(x.label == y.label for x, y in zip(new_f, old_f, strict=True))
            areas = all(
                (x.ego_area is None) == (y.ego_area is None)
                and (x.ego_area is None or (np.array_equal(x.ego_area, y.ego_area)
                                            and np.array_equal(x.road_area, y.road_area)))
                for x, y in zip(new_f, old_f, strict=True))
            same = max(int(x.max()) for x in d) == 0 and masks == n and labels == n and areas
            all_same &= same
            print(f"{scenario} seed {seed:2d} {cond or '-':32s} {world or '':5s} {n:2d} frames: "
                  f"max |diff| {max(int(x.max()) for x in d):3d}, mean |diff| per frame up to "
                  f"{max(float(x.mean()) for x in d):.5f}; masks equal {masks}/{n}, labels "
                  f"{labels}/{n}, areas {'equal' if areas else 'DIFFERENT'}"
                  f"{'' if same else '  <-- differs'}", flush=True)
    print("all bit-identical" if all_same else "DIFFERENCES")
    return 0 if all_same else 1


if __name__ == "__main__":
    raise SystemExit(main())
