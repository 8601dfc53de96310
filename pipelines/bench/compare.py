#!/usr/bin/env python3
"""Side-by-side table of dhcal against the scipy peer, from one `make bench` run.

Reads the peer's JSON (peer_fit.py at N = 33 and 1000, scipy_fit.py at 10 000 and 100 000),
criterion's estimates of the in-process fits, and times the whole dhcal-fit process itself
(median of 11 runs; peak RSS from one more run under GNU time, whose own image is small: a
child's ru_maxrss seen from here would count this Python process's pages, which it shares until
it execs). Writes out/bench/report.md and prints it.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time


def criterion_s(group, name, n):
    path = os.path.join("target", "criterion", group, name, str(n), "new", "estimates.json")
    try:
        with open(path) as f:
            return json.load(f)["median"]["point_estimate"] * 1e-9
    except OSError:
        return None


RUNS = 11
GNU_TIME = "/usr/bin/time"


def peak_rss_mb(cmd):
    """Peak RSS of one run of `cmd` in MB, measured by GNU time; None without it."""
    if not os.access(GNU_TIME, os.X_OK):
        return None
    with tempfile.NamedTemporaryFile("r", suffix=".rss") as f:
        subprocess.run([GNU_TIME, "-f", "%M", "-o", f.name] + cmd, check=True)
        return int(f.read().split()[-1]) / 1024


def run_fit(fit, robot, obs, out, objective="sum-norm"):
    """Median wall time of RUNS runs of the dhcal-fit process, and its report."""
    cmd = [fit, "--robot", robot, "--observations", obs, "--output", out + ".robot.json",
           "--report", out + ".fit.json", "--objective", objective, "-q"]
    times = []
    for _ in range(RUNS):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        times.append(time.perf_counter() - t0)
    with open(out + ".fit.json") as f:
        rep = json.load(f)
    return statistics.median(times), cmd, rep


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--peers", required=True)
    ap.add_argument("--fit", required=True)
    a = ap.parse_args()
    robot = os.path.join(a.peers, "paper_robot.json")
    rows = []
    lines = ["# dhcal against the scipy peer (one run, this machine)", "",
             "Times: peer = scipy's solver call alone (median); dhcal in-process = criterion median of",
             "`dhcal_fit::fit`; dhcal process = the whole `dhcal-fit` binary (start, read JSON, fit, analyse,",
             "write), median of 11. Ratio = peer / dhcal (above 1: dhcal faster).", "",
             "| set | N | objective | peer [ms] | dhcal in-process [ms] | ratio | dhcal process [ms] | ratio | E dhcal / E_ref - 1 | SLSQP E / E_ref - 1 |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for s in ("board", "box"):
        for n in (33, 1000):
            with open(os.path.join(a.out, f"peer_{s}_{n}.json")) as f:
                peer = json.load(f)
            e_ref = peer["reference_sum_norm"]["E_ref_m"]
            obs = os.path.join(a.out, "obs", f"cal_{s}_{n}.observations.json")
            for obj, key in (("sum-norm", "sum-norm"), ("least-squares", "least-squares")):
                pt = peer["results"][key]["time_median_s"]
                ct = criterion_s(f"fit_{s}", obj, n)
                wt, _, rep = run_fit(a.fit, robot, obs, os.path.join(a.out, f"dhcal_{s}_{n}_{obj}"), obj)
                if obj == "sum-norm":
                    ours = f"{rep['e_after_m'] / e_ref - 1:.1e}"
                    slsqp = f"{peer['results'][key]['E_m'] / e_ref - 1:.1e}"
                else:
                    ours = f"SSE {rep['sse_after_m2'] / peer['results'][key]['SSE_m2'] - 1:.1e} vs trf"
                    slsqp = ""
                ctxt = f"{ct * 1e3:.2f}" if ct else "n/a"
                rtxt = f"{pt / ct:.2f}" if ct else "n/a"
                lines.append(f"| {s} | {n} | {obj} | {pt * 1e3:.1f} | {ctxt} | {rtxt} | {wt * 1e3:.1f} | {pt / wt:.2f} | {ours} | {slsqp} |")
    with open(os.path.join(a.out, "scipy_large.json")) as f:
        large = json.load(f)
    lines += ["", "Large N: the whole dhcal-fit process against SLSQP's solve alone.", "",
              "| set | N | SLSQP solve [s] | dhcal process [s] | ratio | peak RSS [MB] | E dhcal / E_SLSQP - 1 |",
              "|---|---:|---:|---:|---:|---:|---:|"]
    for r in large["results"]:
        if r["method"] != "slsqp_sum_norms":
            continue
        s, n = r["sampling"], r["N"]
        obs = os.path.join(a.out, "obs", f"cal_{s}_{n}.observations.json")
        wt, cmd, rep = run_fit(a.fit, robot, obs, os.path.join(a.out, f"dhcal_{s}_{n}"))
        rss = peak_rss_mb(cmd)
        rss_txt = f"{rss:.0f}" if rss else "n/a"
        e_rel = rep["e_after_m"] / r["final"]["E_sum_norms_m"] - 1
        lines.append(f"| {s} | {n} | {r['time_median_s']:.3f} | {wt:.3f} | {r['time_median_s'] / wt:.2f} | {rss_txt} | {e_rel:.1e} |")
    lines += ["", "Beyond the peer's sets (dhcal only, criterion median of `dhcal_fit::fit`, sum-norm, seeded",
              "synthetic data: see stages/fit/benches/fit.rs).", "",
              "| case | N | dhcal in-process [ms] |", "|---|---:|---:|"]
    for name, n in (("puma560-mdh", 1000), ("puma560-mdh", 10000), ("7dof-dh", 1000), ("paper-joint-model", 1000)):
        ct = criterion_s("fit_more", name, n)
        lines.append(f"| {name} | {n} | {ct * 1e3:.2f} |" if ct else f"| {name} | {n} | n/a |")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(a.out, "report.md"), "w") as f:
        f.write(text)
    sys.stdout.write(text)


if __name__ == "__main__":
    main()
