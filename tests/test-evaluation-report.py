#!/usr/bin/python3
"""Test tools/evaluation-report: its clip-by-clip comparison on hand-made numbers, then a --quick
run that must write the page, whose tables must agree with the taptr-eval JSON files it scored
from, and bad options that must be refused with one line.

    test-evaluation-report.py SRCDIR BUILDDIR TMPDIR

Exits non-zero and lists the failures.
"""

import json
import math
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
from taptr_photos import smooth_noise_photos  # noqa: E402
from taptr_testing import Checks, arguments, fresh_dir, load_tool, run  # noqa: E402

CHECKS = Checks()
check = CHECKS.check


def test_paired_difference(er):
    a = {"c0": 3.0, "c1": 1.0, "c2": 5.0, "c3": 9.0, "c4": float("nan")}
    b = {"c0": 1.0, "c1": 2.0, "c2": 1.0, "c4": 4.0}
    p = er.paired_difference(a, b)
    # c3 has no partner and c4 no score: the differences are 2, -1, 4
    check(p is not None and p["clips"] == 3 and p["wins"] == 2, f"paired clips/wins: {p}")
    if p:
        check(abs(p["mean"] - 5 / 3) < 1e-12, f"paired mean {p['mean']}")
        sd = math.sqrt(((2 - 5 / 3) ** 2 + (-1 - 5 / 3) ** 2 + (4 - 5 / 3) ** 2) / 2)
        check(abs(p["se"] - sd / math.sqrt(3)) < 1e-12, f"paired standard error {p['se']}")
    one = er.paired_difference({"c0": 2.0}, {"c0": 3.0})
    check(one is not None and one["mean"] == -1.0 and one["wins"] == 0 and math.isnan(one["se"]),
          f"one clip: {one}")
    check(er.paired_difference({"c0": 1.0}, {"c1": 1.0}) is None, "no common clip gives None")


def run_report(src, args):
    return run([sys.executable, Path(src) / "tools" / "evaluation-report"] + args, timeout=900)


def test_quick_run(src, build, tmp):
    doc, work = tmp / "benchmarks.md", tmp / "work"
    photos = []
    # Smooth random images standing in for the reserved photographs (not installed in CI).
    for p in smooth_noise_photos(tmp, 40, "photo"):
        photos += ["--independent-photo", str(p)]
    r = run_report(src, ["--quick", "--long-clips", "2", "--bench-frames", "8", "--threads", "1",
                         "--bench-threads", "1", "--build", str(build), "--out-doc", str(doc), "--work", str(work)]
                   + photos)
    if not check(r.returncode == 0, f"--quick run failed ({r.returncode}): {r.stderr[-2000:]}"):
        return
    text = doc.read_text()
    for section in ("## Headline: the independent 48-frame set", "## Query groups: independent set",
                    "## Query groups: independent-long set", "### Training generator's sets (not evidence of transfer)",
                    "## Accuracy and speed", "### Against the baselines, clip by clip",
                    "### Streaming speed (taptr-bench)", "## Reading the numbers"):
        check(section in text, f"page lacks '{section}'")
    for png in ("accuracy-vs-speed.png", "accuracy-vs-length.png", "tracks-strip.png"):
        check((tmp / "benchmarks" / png).is_file(), f"plot {png} missing")

    def scored(set_name, run_id):
        with open(work / "runs" / set_name / f"{run_id}.json") as f:
            return json.load(f)

    # The accuracy table against the JSON means.
    rows = re.findall(r"^\| (first|long) \| (\w+) \| (final|[\w, -]+?) \| ([\d.]+|nan) \| ", text, re.M)
    check(len(rows) >= 8, f"accuracy table rows: {len(rows)}")
    for set_name, method, mode, aj in rows:
        run_id = method if method in ("static", "lk", "dis") else f"{method}-{mode}"
        if run_id == f"{method}-{mode}" and mode not in ("final", "refined"):
            continue
        m = scored(set_name, run_id)["mean"]["average_jaccard"]
        check(f"{m:.1f}" == aj, f"{set_name} {run_id}: page AJ {aj}, taptr-eval {m:.1f}")

    # The independent sets' rows and the headline's group cells against the JSON means.
    irows = re.findall(r"^\| (independent|independent-long) \| (\w+) \| (final|refined|baseline) \| ([\d.]+|nan) \| ",
                       text, re.M)
    check(len(irows) == 10, f"independent rows: {irows}")
    for set_name, method, mode, aj in irows:
        run_id = method if mode == "baseline" else f"{method}-{mode}"
        m = scored(set_name, run_id)["mean"]["average_jaccard"]
        check(f"{m:.1f}" == aj, f"{set_name} {run_id}: page AJ {aj}, taptr-eval {m:.1f}")
    head = text.split("## Headline: the independent 48-frame set")[1].split("\n## ")[0]
    hrows = re.findall(r"^\| (\w+) \| (final|refined|baseline) \| \*\*([\d.]+|nan)\*\* / [^|]+ \| ([^|]+) \| ([^|]+) \|",
                       head, re.M)
    check(len(hrows) == 5, f"headline rows: {hrows}")
    for method, mode, aj, g0, later in hrows:
        run_id = method if mode == "baseline" else f"{method}-{mode}"
        for g, cell in (("frame 0", g0), ("later", later)):
            path = work / "groups" / "independent" / f"group-{g}" / f"{run_id}.json"
            if check(path.is_file(), f"no group scores {path}"):
                with open(path) as f:
                    m = json.load(f)["mean"]["average_jaccard"]
                check(cell.strip().startswith(f"{m:.1f} /"), f"headline {run_id} {g}: {cell} against {m:.1f}")

    # The clip-by-clip table against the per-clip JSON entries.
    prow = re.findall(r"^\| (first|long) \| (\w+) \| (final|refined) \| (lk|dis) \| ([+−±][\d.]+)(?: ± ([\d.]+))?[^|]* \| (\d+) of (\d+) \|",
                      text, re.M)
    check(len(prow) == 8, f"clip-by-clip rows: {prow}")
    for set_name, model, mode, base, mean, se, wins, clips in prow:
        mc = scored(set_name, f"{model}-{mode}")["clips"]
        bc = scored(set_name, base)["clips"]
        d = [mc[c]["average_jaccard"] - bc[c]["average_jaccard"] for c in mc]
        mean_v = float(mean.replace("−", "-").replace("±", ""))
        check(abs(mean_v - sum(d) / len(d)) < 0.051, f"{set_name} {base}: mean {mean} against {d}")
        check(int(clips) == len(d) and int(wins) == sum(x > 0 for x in d), f"{set_name} {base}: {wins} of {clips}, {d}")
        if len(d) > 1:
            m = sum(d) / len(d)
            want = math.sqrt(sum((x - m) ** 2 for x in d) / (len(d) - 1) / len(d))
            check(se != "" and abs(float(se) - want) < 0.051, f"{set_name} {base}: s.e. {se}, want {want:.2f}")


def test_bad_options(src, build, tmp):
    for args, words in ((["--gaps", "0"], "--gaps"), (["--long-clips", "0"], "--long-clips"),
                        (["--model", "x=" + str(tmp / "missing.safetensors")], "model file not found"),
                        (["--build", str(tmp / "nowhere")], "tool not found"),
                        (["--sets", "first,bogus"], "--sets")):
        out = tmp / "refused.md"
        r = run_report(src, args + ["--quick", "--out-doc", str(out), "--work", str(tmp / "refused")])
        lines = r.stderr.strip().splitlines()
        check(r.returncode == 1 and len(lines) == 1 and "evaluation-report: error:" in lines[0] and words in lines[0],
              f"{args}: rc {r.returncode}, stderr {r.stderr!r}")
        check(not out.exists(), f"{args}: a page was written")


def main():
    src, build, tmp = arguments("SRCDIR", "BUILDDIR", "TMPDIR")
    fresh_dir(tmp)
    er = load_tool(src, "evaluation-report")
    test_paired_difference(er)
    test_bad_options(src, build, tmp)
    test_quick_run(src, build, tmp)
    return CHECKS.exit_status()


if __name__ == "__main__":
    sys.exit(main())
