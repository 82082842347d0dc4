#!/usr/bin/python3
"""Test tools/training-campaign's pure parts: the stretches it trains in (their schedule, the recipe
changes due, the recipe of a new run), --stretch-args as tools/device-session.sh reads it, a
curve file that gains a column, and what --score-only scores.

    test-training-campaign.py SRCDIR TMPDIR

No training or scoring is run (--score-only runs with its scoring replaced by a record). Exits non-zero and lists the failures.
"""
import csv
import os
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
from taptr_testing import Checks, arguments, load_tool, run  # noqa: E402

CHECKS = Checks()
check = CHECKS.check


def value(options, flag):
    return options[options.index(flag) + 1] if flag in options else None


def main():
    src, tmp = arguments("SRCDIR", "TMPDIR")
    os.makedirs(tmp, exist_ok=True)
    tool = os.path.join(src, "tools", "training-campaign")
    tc = load_tool(src, "training-campaign")

    # A stretch ends at the next curve point, annealed x0.1 ANNEAL steps before it.
    target, o = tc.stretch_options(2120)
    check(target == 2500 and value(o, "--steps") == "2500", f"target: {target} {o}")
    check(value(o, "--lr-drops") == ",".join(str(2500 - d) for d in tc.ANNEAL), f"drops: {o}")
    # The recipe changes due at that step, in order, and none that are not due yet.
    due = [c for since, changes in tc.RECIPE_CHANGES if 2120 >= since for c in changes]
    check(o[4:] == due, f"changes at 2120: {o[4:]} against {due}")
    target, o = tc.stretch_options(1000)
    check(o[4:] == [c for since, changes in tc.RECIPE_CHANGES if 1000 >= since for c in changes], f"at 1000: {o}")
    # Each change is due from its own step on, not a step before.
    for since, changes in tc.RECIPE_CHANGES:
        at, before = tc.stretch_options(since)[1][4:], tc.stretch_options(since - 1)[1][4:]
        check(at[len(at) - len(changes):] == changes and len(before) == len(at) - len(changes),
              f"the change at {since}: {before} -> {at}")
    # A checkpoint at a curve point goes on to the next one.
    check(tc.stretch_options(2000)[0] == 2500, "from a curve point")
    # A new run: the recipe from the shipped model, after its schedule.
    target, o = tc.stretch_options(None)
    check(target == tc.EVERY and o[4:] == tc.RECIPE and value(o, "--init").endswith("taptr-default.safetensors"),
          f"new run: {o}")
    # --steps ends the campaign earlier; the schedule follows that end.
    target, o = tc.stretch_options(1400, steps=1450)
    check(target == 1450 and value(o, "--lr-drops") == "1300,1400", f"capped: {o}")
    check(value(tc.stretch_options(10, steps=40)[1], "--lr-drops") == "1,1", "drops before step 1 are clamped")

    # A new run's recipe trains half of its steps on 48-frame clips.
    check(value(tc.RECIPE, "--frames") == "48" or value(tc.RECIPE, "--alternate-frames") == "48",
          f"48-frame clips: {tc.RECIPE}")

    # A run of another lineage is refused (its recipe changes are not this driver's); no run, or one
    # of this lineage, is not.
    state = os.path.join(tmp, "state")
    rundir = os.path.join(state, "run")
    shutil.rmtree(state, ignore_errors=True)
    os.makedirs(rundir)
    tc.check_lineage(state, rundir)  # no checkpoint
    with open(os.path.join(rundir, "trainer.json"), "w") as f:
        f.write('{"step": 40}')
    try:
        tc.check_lineage(state, rundir)
        check(False, "a run without a lineage file (lineage A) was continued")
    except tc.Failure as e:
        check("lineage A" in str(e) and "move it aside" in str(e) and "models" in str(e), f"refusal: {e}")
    Path(state, "lineage").write_text(tc.LINEAGE + "\n")
    tc.check_lineage(state, rundir)
    r = run(["/usr/bin/python3", tool, "--state", state, "--plot"])
    check(r.returncode != 0 and f"no rows of lineage {tc.LINEAGE}" in r.stderr, f"--plot without rows: {r.stderr}")

    # --stretch-args prints the same, one per line, for a step or a new run.
    r = run(["/usr/bin/python3", tool, "--stretch-args", "2120"])
    check(r.returncode == 0 and r.stdout.split("\n")[:-1] == tc.stretch_options(2120)[1], f"--stretch-args: {r.stdout}")
    r = run(["/usr/bin/python3", tool, "--stretch-args", "new"])
    check(r.returncode == 0 and r.stdout.split("\n")[:-1] == tc.stretch_options(None)[1], "--stretch-args new")
    for bad in ("x", "-5", "1.5"):
        r = run(["/usr/bin/python3", tool, "--stretch-args", bad])
        check(r.returncode != 0 and "Traceback" not in r.stderr and r.stdout == "", f"--stretch-args {bad}: {r.stderr}")

    # A curve written before a column was added is rewritten with it, rows kept.
    path = os.path.join(tmp, "curve.csv")
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["step", "dev_aj"])
        w.writeheader()
        w.writerow({"step": 0, "dev_aj": "46.6"})
    tc.append_row(path, ["step", "dev_aj", "late_aj"], {"step": 500, "dev_aj": "46.5", "late_aj": "21.3"})
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    check([(r["step"], r["dev_aj"], r["late_aj"]) for r in rows] == [("0", "46.6", ""), ("500", "46.5", "21.3")],
          f"rewritten curve: {rows}")
    # The curve's fields include the late set's, and so do the table's vtest fields.
    check({"late_aj", "late_within_2px", "late_dragged"} <= set(tc.CURVE_FIELDS) and "late_aj" in tc.VTEST_FIELDS,
          "late-set fields")
    # --score-only: the curve points exported to models/ and not yet in the curve, then the current
    # checkpoint, whatever its step; nothing trained, the rows appended in that order.
    state = os.path.join(tmp, "score-only")
    shutil.rmtree(state, ignore_errors=True)
    os.makedirs(os.path.join(state, "run"))
    os.makedirs(os.path.join(state, "models"))
    Path(state, "lineage").write_text(tc.LINEAGE + "\n")
    Path(state, "run", "trainer.json").write_text('{"step": 900}')
    for step in (0, 500, 700, 1000):
        Path(state, "models", f"step-{step}.safetensors").write_text("")
    Path(state, "models", "step-x.safetensors").write_text("")
    tc.append_curve(state, {"step": 0, "lineage": tc.LINEAGE, "dev_aj": "49.4"})
    tc.append_curve(state, {"step": 1000, "lineage": "A", "dev_aj": "47.0"})  # another lineage's row
    scored = []

    def fake_score(state_, step, threads):
        scored.append(step)
        return {"step": step, "lineage": tc.LINEAGE, "dev_aj": f"{step}"}

    def no_training(*args, **kwargs):
        raise AssertionError(f"--score-only ran {args[0] if args else kwargs}")

    saved = (tc.score, tc.ensure_inputs, tc.plot, tc.subprocess.run)
    tc.score, tc.ensure_inputs, tc.plot, tc.subprocess.run = fake_score, lambda s: "bank", lambda s: None, no_training
    try:
        status = tc.main(["training-campaign", "--state", state, "--score-only"])
    finally:
        tc.score, tc.ensure_inputs, tc.plot, tc.subprocess.run = saved
    check(status == 0 and scored == [500, 1000, 900], f"--score-only scored {scored} (status {status})")
    steps = [(r["step"], r["lineage"]) for r in tc.curve_rows(state)]
    check(steps == [("0", tc.LINEAGE), ("1000", "A"), ("500", tc.LINEAGE), ("1000", tc.LINEAGE), ("900", tc.LINEAGE)],
          f"the curve after --score-only: {steps}")
    return CHECKS.exit_status(passed=None)


if __name__ == "__main__":
    sys.exit(main())
