"""The search's cost per step at two revisions side by side, on the same jobs, and whether their
reports agree: for a change meant to make the search faster without changing what it computes.
BASE (a git revision, e.g. HEAD~2) is built once into target/bench-base (a git worktree under
it); the working tree's worker is built as usual. Each job runs offline (`oga-worker run`, every
core) ROUNDS times (default 2) at each revision, alternating which goes first, and the fastest
run of each counts. PARTS lists the jobs (default "wave10 cone1:both impeller:kf impeller:both"):
`waveN` (`wave --passes N`, calibrated K*, kf), `cone1:CASE` (`cone --passes 1`, five tuned
axes), `impeller:CASE` (IMPELLER, the path of LinuxCNC's impeller, cut after its first FIRST
lines, default 130, as bench/long-part.sh). Prints per job the search's ms per step at each
revision, their ratio, and whether every run's report is the same once timings are left out.
The worktree is removed at the end; the base's build stays in target/bench-base/target.
Usage: BASE=HEAD~2 IMPELLER=path/to/impeller-7bl-xyzac.ngc python3 bench/revisions.py"""
import json, os, subprocess, sys, tempfile, time
import loopback

root = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
base = os.environ.get("BASE") or sys.exit("give BASE, a git revision to compare against")
rounds = int(os.environ.get("ROUNDS", "2"))
parts = os.environ.get("PARTS", "wave10 cone1:both impeller:kf impeller:both").split()

base_dir = os.path.join(root, "target", "bench-base")
tree = os.path.join(base_dir, "tree")
subprocess.run(["git", "worktree", "remove", "--force", tree], cwd=root, capture_output=True)
subprocess.run(["git", "worktree", "add", "--detach", "--force", tree, base], cwd=root, check=True)
build = lambda cwd, target: subprocess.run(
    ["cargo", "build", "--release", "-q", "-p", "oga-worker", "--target-dir", target], cwd=cwd, check=True)
build(tree, os.path.join(base_dir, "target"))
build(root, os.path.join(root, "target"))
workers = {"base": os.path.join(base_dir, "target/release/oga-worker"),
           "head": os.path.join(root, "target/release/oga-worker")}
revision = subprocess.check_output(["git", "rev-parse", "--short", base], cwd=root, text=True).strip()


def spec_of(part):
    W = workers["head"]
    name, _, case = part.partition(":")
    if name.startswith("wave"):
        return loopback.job_spec(W, name)
    if name == "cone1":
        spec = json.loads(subprocess.check_output([W, "example", "cone", "--passes", "1"]))
        spec["search"].update({"case": case or "kf", "axes": ["x", "y", "z", "a", "c"]})
        return spec
    if name == "impeller":
        os.environ.setdefault("FIRST", "130")
        os.environ["CASE"] = case or "kf"
        return loopback.job_spec(W, os.environ.get("IMPELLER") or sys.exit("give IMPELLER, the impeller's path"))
    sys.exit(f"unknown part {part}")


def untimed(o):
    """The report without its wall times (and the thread count they depend on)."""
    if isinstance(o, dict):
        return {k: untimed(v) for k, v in o.items() if "elapsed" not in k and k != "threads"}
    if isinstance(o, list):
        return [untimed(v) for v in o]
    return o


print(f"search cost per step, base {revision} against the working tree, fastest of {rounds} runs each, offline on every core")
print("| job | steps | base ms/step | head ms/step | base / head | reports |")
print("|---|---|---|---|---|---|")
for part in parts:
    spec = spec_of(part)
    with tempfile.TemporaryDirectory() as d:
        job = os.path.join(d, "job.json")
        json.dump(spec, open(job, "w"))
        best, reports, steps = {}, [], {}
        for i in range(rounds):
            for rev in (("base", "head") if i % 2 == 0 else ("head", "base")):
                r = json.loads(subprocess.check_output([workers[rev], "run", job, "--json"]))
                s = r["elapsed_s"]["search"]
                best[rev] = min(best.get(rev, s), s)
                steps[rev] = r["search"]["steps"]
                reports.append(untimed(r))
    ms = {rev: 1000 * best[rev] / max(steps[rev], 1) for rev in best}
    same = "identical" if all(r == reports[0] for r in reports) else "DIFFER"
    steps = steps["head"]
    print(f"| {part} | {steps} | {ms['base']:.2f} | {ms['head']:.2f} | {ms['base'] / ms['head']:.2f}x | {same} |", flush=True)

subprocess.run(["git", "worktree", "remove", "--force", tree], cwd=root, check=True)
