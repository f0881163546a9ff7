"""Today's ensemble member against the member of the day issue 19 was filed, on one core.

Issue 19 raised notebook 10's ensemble from 50 members to 160 (16 seeds x 5 correlation
lengths x 2 surface families) and asked that a member get several times cheaper, with a
benchmark that prints the ratio against that day's member.  That member is the code of
32cd781, the commit the issue was filed against (the parent of its first commit, 57575bd).
This script unpacks that commit's ``vsibf/`` (``git archive``) into a temporary directory,
which it removes at the end.  It then times the same member with that package and with
today's, in child processes started alternately, ``--rounds`` of each.

The member is the paper's three cases and the improved row ("deconvolution 2n=2") on one
Gaussian surface (seed 3, 50 mm, the paper's recipe), with the default settings of each
commit. Its lines run in the child process, one after another, with one BLAS thread. So the
ratio is in core-seconds: 32cd781 ran the lines on a pool, today the members go on the
pool whole.

Each child's first member is untimed (imports, numba's cache). The script prints every
timed member, the ratio of the best and of the sums, and each case's centre RMS both ways.
The two do not give the same numbers: the line solver changed (the compiled
Levenberg-Marquardt "lm" instead of scipy's trf), and today's member computes more (the
line changes with the beam on). The ratio is therefore the cost of a member as notebook 10
computes it then and now.  This host's speed drifts by tens of per cent within minutes, so
only the ratio, taken from runs close together, is meaningful.

Needs the repository's history: a clone, not a shallow one or an archive.

    .venv/bin/python benchmarks/bench_member_issue19.py [--rounds 2] [--per-child 2]
"""

import argparse
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: The commit issue 19 was filed against (its first commit, 57575bd, is this one's child).
ISSUE_DAY = "32cd781"
SEED, CORR_LENGTH_MM = 3, 50.0

# One member per timing, run by each child; ``argv``: package root, seed, correlation
# length (mm), number of timed members.  An inline executor of its own: 32cd781 has none.
CHILD = r"""
import concurrent.futures as cf, hashlib, json, sys, time, warnings
from pathlib import Path

warnings.simplefilter("ignore")
import vsibf
from vsibf.judge import ensemble as en
from vsibf.pipeline import case as pc
from vsibf.pipeline.cases import improved_cases, paper_cases

root, seed, cl, n = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
if Path(vsibf.__file__).resolve().parent != (root / "vsibf").resolve():
    sys.exit(f"imported {vsibf.__file__}, expected the package under {root}")


class Inline(cf.Executor):
    def submit(self, fn, /, *args, **kwargs):
        fut = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            fut.set_exception(exc)
        return fut


specs = paper_cases() + [s for s in improved_cases() if s.name == "deconvolution 2n=2"]
z = en.ensemble_surface(seed, cl)
times = []
for k in range(n + 1):
    t0 = time.perf_counter()
    results = pc.run_cases(z, specs, pc.FiguringSettings(), executor=Inline(), progress=False)
    rows = en.member_rows(results, seed=seed, corr_length_mm=cl, pv_method=z.attrs["pv_method"])
    if k:
        times.append(time.perf_counter() - t0)
print(json.dumps({
    "times_s": times,
    "surface_sha256": hashlib.sha256(z.values.tobytes()).hexdigest(),
    "rms_centre_nm": {r["case"]: r["rms_centre_nm"] for r in rows},
}))
"""


def unpack_issue_day(dest: Path) -> Path:
    """``vsibf/`` of :data:`ISSUE_DAY` under ``dest`` (from ``git archive``); returns ``dest``."""
    probe = subprocess.run(
        ["git", "-C", str(REPO), "cat-file", "-e", f"{ISSUE_DAY}^{{commit}}"],
        capture_output=True,
    )
    if probe.returncode:
        sys.exit(
            f"commit {ISSUE_DAY} (issue 19's day) is not in {REPO}'s history: this benchmark "
            "needs a full clone (in a shallow one, `git fetch --unshallow` first)"
        )
    tar = subprocess.run(
        ["git", "-C", str(REPO), "archive", "--format=tar", ISSUE_DAY, "vsibf"],
        capture_output=True,
        check=True,
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
        tf.extractall(dest, filter="data")
    return dest


def run_child(root: Path, per_child: int) -> dict:
    """Run :data:`CHILD` with the package under ``root``; its JSON result."""
    env = dict(os.environ, PYTHONPATH=str(root))
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(root), str(SEED), str(CORR_LENGTH_MM), str(per_child)],
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
    )
    if out.returncode:
        sys.exit(f"the member under {root} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2, help="child processes of each, alternating")
    ap.add_argument("--per-child", type=int, default=2, help="timed members per child")
    args = ap.parse_args()
    for name in ("rounds", "per_child"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    with tempfile.TemporaryDirectory(prefix="vsibf-issue19-") as tmp:
        roots = {ISSUE_DAY: unpack_issue_day(Path(tmp)), "today": REPO}
        runs: dict[str, list[dict]] = {k: [] for k in roots}
        for _ in range(args.rounds):
            for label, root in roots.items():
                runs[label].append(run_child(root, args.per_child))
    times = {k: [t for r in v for t in r["times_s"]] for k, v in runs.items()}
    same_surface = {r["surface_sha256"] for v in runs.values() for r in v}
    print(
        f"member: the paper's 3 cases + the improved row, Gaussian surface, seed {SEED}, "
        f"{CORR_LENGTH_MM:g} mm, lines inline on 1 core; {args.rounds} alternating child "
        f"processes of each, {args.per_child} timed members per child"
    )
    print(f"  the same surface both ways: {len(same_surface) == 1}")
    for label, ts in times.items():
        print(f"  {label:8s} " + "  ".join(f"{t:6.2f} s" for t in ts))
    old, new = times[ISSUE_DAY], times["today"]
    print(
        f"ratio {ISSUE_DAY} / today: best {min(old) / min(new):.2f}, sums {sum(old) / sum(new):.2f}"
    )
    rms_old, rms_new = runs[ISSUE_DAY][-1]["rms_centre_nm"], runs["today"][-1]["rms_centre_nm"]
    for case, a in rms_old.items():
        b = rms_new[case]
        print(f"  {case:20s} centre RMS {ISSUE_DAY} {a:.4f} nm, today {b:.4f} nm ({b / a:.3f}x)")


if __name__ == "__main__":
    main()
