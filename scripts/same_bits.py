"""Are this tree's CPU trajectories the same bits as another commit's? A study started on one commit
goes on on the next only when they are, so every kernel change is checked with this.

    git worktree add --detach ../voxtai-base <commit>
    python scripts/same_bits.py --against ../voxtai-base [--steps 60] [--precision f64] [--only 'walker_*']
    python scripts/same_bits.py --against . --compile quick --base-compile optimized  # the two compile modes

Each tree replays, in its own Python process, the first `--steps` steps of EvoGym recordings on the
CPU: three Walker-v0 references, the sine case of every fixed-terrain task and every recording of
the worlds with other bodies (tests/data). Every array (positions, velocities, rewards,
observations, the other bodies' points) is compared byte for byte; a case whose task the other
tree does not know is listed as skipped. Exit status 1 when any array differs."""

from __future__ import annotations

import argparse
import fnmatch
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

# voxtai.sim.backend.COMPILE_MODES, written out: the child that replays the base tree runs this file
# against a voxtai that may predate them.
COMPILE_MODES = ("optimized", "quick")
ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"


def cases(only: list[str]) -> list[Path]:
    walker = [DATA / f"walker_{name}.npz" for name in ("biped_sine", "worm_random", "random1_3_sine")]
    every = walker + sorted((DATA / "tasks").glob("*_sine.npz")) + sorted((DATA / "objects").glob("*.npz"))
    return [p for p in every if not only or any(fnmatch.fnmatch(p.name, pattern) for pattern in only)]


def dump(out: Path, steps: int, precision: str, only: list[str]) -> None:
    """Replay every case known to the voxtai on sys.path; write its arrays to out/<case>.npz."""
    from voxtai.sim.replay import load_case, replay
    from voxtai.sim.worlds import TASK_NAMES

    loaded = []
    for path in cases(only):
        arrays = np.load(path)
        task = str(arrays["task"]) if "task" in arrays.files else "Walker-v0"
        if task not in TASK_NAMES:
            print(f"skipped {path.name}: this tree has no task {task}")
            continue
        case = load_case(path)
        case.actions = case.actions[:steps]
        loaded.append(case)
    for case, ours in zip(loaded, replay(loaded, arch="cpu", precision=precision)):
        arrays = {"pos": ours.pos, "vel": ours.vel, "reward": ours.reward}
        if ours.obs is not None:
            arrays["obs"] = ours.obs
        arrays.update({f"pos_{name}": points for name, points in (ours.bodies or {}).items()})
        np.savez(out / f"{case.name}.npz", **arrays)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", type=Path, help="the other tree (a worktree of the base commit)")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--precision", default="f64", choices=("f64", "f32"))
    parser.add_argument("--only", action="append", default=[], help="case file names matching this glob only")
    parser.add_argument("--compile", choices=COMPILE_MODES, help="this tree's compile mode "
                        "($VOXTAI_COMPILE, voxtai.sim.backend.compile_mode; default: as set)")
    parser.add_argument("--base-compile", choices=COMPILE_MODES, help="the base's compile mode")
    parser.add_argument("--dump", type=Path, help=argparse.SUPPRESS)  # the child's job
    args = parser.parse_args()
    if args.dump:
        dump(args.dump, args.steps, args.precision, args.only)
        return 0
    if args.against is None or not (args.against / "voxtai").is_dir():
        print("error: --against must name a checkout of voxtai (a folder holding voxtai/)")
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        outs = {}
        for label, tree, mode in (("this tree", ROOT, args.compile), ("base", args.against.resolve(), args.base_compile)):
            out = Path(tmp) / label.replace(" ", "_")
            out.mkdir()
            env = dict(os.environ, PYTHONPATH=str(tree), **({"VOXTAI_COMPILE": mode} if mode else {}))
            print(f"{label}: replaying from {tree}{f' ({mode} compile)' if mode else ''}", flush=True)
            subprocess.run([sys.executable, __file__, "--dump", str(out), "--steps", str(args.steps),
                            "--precision", args.precision, *[a for p in args.only for a in ("--only", p)]],
                           env=env, check=True, cwd=tree)
            outs[label] = out
        ours, base = outs["this tree"], outs["base"]
        compared = differ = 0
        for path in sorted(base.glob("*.npz")):
            mine = ours / path.name
            if not mine.exists():
                print(f"missing here: {path.stem}")
                differ += 1
                continue
            a, b = np.load(mine), np.load(path)
            for key in sorted(set(a.files) | set(b.files)):
                compared += 1
                if key not in a.files or key not in b.files:
                    print(f"differs: {path.stem} {key} (in one tree only)")
                elif a[key].shape != b[key].shape:
                    print(f"differs: {path.stem} {key} (shapes {a[key].shape} and {b[key].shape})")
                elif a[key].tobytes() != b[key].tobytes():
                    print(f"differs: {path.stem} {key} (max gap {np.abs(a[key] - b[key]).max()})")
                else:
                    continue
                differ += 1
        cases_base = len(list(base.glob("*.npz")))
        print(f"{compared - differ} of {compared} arrays identical ({cases_base} cases, {args.steps} steps, "
              f"{args.precision})")
        return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
