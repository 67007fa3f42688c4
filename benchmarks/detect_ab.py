"""Two source trees' whole detections timed against each other on a noisy machine: the
server's default scorers and both end effectors, in-process, each tree in its own child
process, the trees alternating round by round so that a change of the machine's speed moves
both alike; and whether their answers are the same (the grasps' poses, scores and widths, and
the bin fit, to the bit), with the CPU model. Run, from the repository root:

    git worktree add /tmp/graspd-before HEAD~3
    python benchmarks/detect_ab.py /tmp/graspd-before [--rounds 5 --calls 6]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REALDATA = ROOT.parent / "shared" / "realdata"
SCENES = ["sample", "arc-twocam", "arc-suction"]

CHILD = """
import hashlib, json, sys, time
from pathlib import Path
from service.client import load_request
from service.grasping.detector import Detector
from service.serve.settings import ServerSettings

folders, calls = json.loads(sys.argv[1]), int(sys.argv[2])
settings = ServerSettings()
detector = Detector(
    Path("models"), {"suction": settings.suction_scorer, "gripper": settings.gripper_scorer}
)
out = {}
for folder in folders:
    request = load_request(folder)
    detector.detect(request)
    totals, stages = [], {}
    for _ in range(calls):
        start = time.perf_counter()
        answer = detector.detect(request)
        totals.append((time.perf_counter() - start) * 1000)
        for stage, ms in answer.timings_ms.items():
            stages.setdefault(stage, []).append(ms)
    kept = answer.model_dump(include={"grasps", "bin"}, mode="json")
    digest = hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()[:12]
    out[Path(folder).name] = {"totals": totals, "stages": stages, "answer": digest}
print(json.dumps(out))
"""


def run_tree(tree: Path, folders: list[str], calls: int) -> dict:
    """One child process of `tree`'s code and models: each scene folder `calls` times after one
    warm-up call."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(folders), str(calls)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before", type=Path, help="the other source tree (a git worktree)")
    parser.add_argument("--after", type=Path, default=ROOT, help="default: this repository")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--calls", type=int, default=6, help="timed calls per scene per round")
    parser.add_argument(
        "--scenes",
        nargs="+",
        choices=SCENES,
        default=SCENES,
        help="the bundled sample and the real scenes in ../shared/realdata where they are there",
    )
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT))
    from service.core.scene import sample_scene_dir
    from service.core.version import cpu_model

    folders = [str(sample_scene_dir())] if "sample" in args.scenes else []
    folders += [
        str(REALDATA / name)
        for name in SCENES[1:]
        if name in args.scenes and (REALDATA / name).is_dir()
    ]
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    print(f"# {cpu_model()}, {os.cpu_count()} cores; {args.rounds} rounds x {args.calls} calls")
    for round_index in range(args.rounds):
        for name, tree in trees.items():
            runs[name].append(run_tree(tree, folders, args.calls))
        print(f"round {round_index + 1} of {args.rounds} done", file=sys.stderr)
    print(
        "| scene | before ms (median) | after ms | after / before | same answer (bin and grasps) |"
    )
    print("|---|---|---|---|---|")
    for folder in folders:
        scene = Path(folder).name
        medians = {
            name: statistics.median(t for run in runs[name] for t in run[scene]["totals"])
            for name in trees
        }
        answers = {name: {run[scene]["answer"] for run in runs[name]} for name in trees}
        if any(len(a) > 1 for a in answers.values()):
            same = "varies from run to run: " + ", ".join(
                f"{name} {len(a)} distinct" for name, a in answers.items()
            )
        else:
            same = "yes" if answers["before"] == answers["after"] else "no"
        print(
            f"| {scene} | {medians['before']:.0f} | {medians['after']:.0f} | "
            f"{medians['after'] / medians['before']:.2f} | {same} |"
        )
    for folder in folders:
        scene = Path(folder).name
        for name in trees:
            stages: dict[str, list[float]] = {}
            for run in runs[name]:
                for stage, values in run[scene]["stages"].items():
                    stages.setdefault(stage, []).extend(values)
            text = ", ".join(f"{k} {statistics.median(v):.0f}" for k, v in stages.items())
            print(f"- {scene}, {name}: {text}")


if __name__ == "__main__":
    main()
