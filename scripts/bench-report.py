#!/usr/bin/env python3
"""Writes the generated tables of docs/benchmarks.md from criterion's own output.

Usage:
    cargo bench --bench run                  # or any other bench
    python3 scripts/bench-report.py          # rewrites the blocks of the benches found
    python3 scripts/bench-report.py --self-test

For every bench in `benches/*.rs` that has results under `target/criterion/` (or under
`$CARGO_TARGET_DIR/criterion/` when that is set, as cargo does; each
benchmark's `new/estimates.json` and `new/benchmark.json`), the block between
`<!-- bench-report:NAME:begin -->` and `<!-- bench-report:NAME:end -->` in the report is
replaced by a table (benchmark id, mean, 95 % interval of the mean, throughput where the
bench declares one) with the machine (CPU model from /proc/cpuinfo, core count, memory),
the date of the results and the command that reproduces them. Blocks of benches without
results are left as they are, so one bench can be rerun and its table regenerated alone.

Figures that a bench prints beside criterion's (the net curves' angles and factorisations,
the load generator's latency percentiles) are included from a machine-readable file when
one exists: `target/bench-figures/NAME.json`, an object with `"columns"` (a list of
headers), `"rows"` (a list of lists) and optionally `"caption"`. For `net_curve`, the lines
it prints on stderr (`net_curve R = 2: 163 elements, ...`) can be given with
`--net-curve-log FILE` instead.

Benchmarks are assigned to benches by the group and function names in each bench's source
(`benchmark_group("...")`, `bench_function("...")`). Python 3 standard library only.
"""

import argparse
import datetime
import json
import os
import re
import sys
import tempfile

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

# One line per bench: what it measures (read from benches/*.rs), and the unit of its
# criterion throughput, if it declares one.
BENCHES = {
    "run": {
        "about": "The engine alone on the paper's 18-bay example (Eq. 33 energy, Eq. 32 "
        "motion over 10,000 s): at 10,001 samples, scaled in samples (1,001 to 100,001) "
        "and in bays (6 to 180), and with gravity and the actual motion.",
    },
    "service": {
        "about": "Service latencies over loopback against an in-process server (SQLite, the "
        "real engine): submit-to-done of the paper example with fresh parameters (POST, "
        "then its SSE stream to `done`), and one `GET /v1/jobs/{id}` of a finished job.",
    },
    "scale_out": {
        "about": "The PostgreSQL queue: a durable submission, the per-job queue overhead "
        "(claim, lease renewal, completion) without computing, the engine on one small job, "
        "and the throughput of 60-job batches over 1, 2 and 3 `meshdeploy serve` instances.",
        "throughput_unit": "jobs/s",
    },
    "net_curve": {
        "about": "The full deployment curve (90 deg down to 1 deg) of generated, form-found "
        "nets of the paper's family (163 to 9,967 elements; 99,361 with "
        "`NET_BENCH_LARGE=1`), split nets also factorised whole (`_whole`).",
    },
    "plan": {
        "about": "Motion planning: the planner alone (corridor, time-optimal motion and its "
        "force-limited arcs integrated) on the paper's 18-bay Eq. 33 case with a 500 N cable "
        "at 2,001 and 20,001 grid points, the closest motion "
        "to the paper's 180 s motion as a whole job, and whole jobs on "
        "the paper's 163-element generated net (net curve, plan, evaluation) beside the same "
        "job with its three-stage motion; 9,967 elements with `PLAN_BENCH_LARGE=1`.",
    },
    "rest_load": {
        "about": "REST latency at a fixed request rate (10,000 requests/s over 100 "
        "keep-alive connections, open loop, the generator and the server pinned to one core "
        "each) of `GET /v1/jobs/{id}` and `GET /healthz`, with CPU time and memory; not a "
        "criterion bench, it prints its figures.",
    },
    "study": {
        "about": "Design studies through an in-process server (SQLite, the real engine, a "
        "worker per core): a 1,000-point grid over the paper's 18-bay Eq. 33 job cold and "
        "fully cached, a 100-point study over a generated net of about 1,000 elements "
        "beside the same jobs run on as many threads without the service, and the "
        "submission of a 10,000-point grid to its 202 answer.",
    },
    "dashboard": {
        "about": "The dashboard in headless Chromium over WebDriver, against an in-process "
        "server: a fresh load of a succeeded job's page with 100,001 samples (the paper's "
        "18-bay example), from navigation start to the first frame with its summary and "
        "plots drawn, as the page measures it.",
    },
}

BEGIN = "<!-- bench-report:{}:begin -->"
END = "<!-- bench-report:{}:end -->"


def machine():
    """CPU model, core count and memory of this machine, from /proc."""
    model, cores = "unknown CPU", os.cpu_count() or 0
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        if names:
            model, cores = names[0], len(names)
    except OSError:
        pass
    memory = ""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    memory = ", {:.0f} GiB".format(int(line.split()[1]) / 2**20)
    except OSError:
        pass
    return "{}, {} cores{}".format(model, cores, memory)


def bench_ids(benches_dir):
    """Map of criterion group ids to the bench (file stem) that defines them."""
    owner = {}
    pattern = re.compile(r'(?:benchmark_group|bench_function)\(\s*"([^"]+)"')
    for name in sorted(os.listdir(benches_dir)):
        if not name.endswith(".rs"):
            continue
        with open(os.path.join(benches_dir, name)) as f:
            for group in pattern.findall(f.read()):
                owner.setdefault(group, name[:-3])
    return owner


def load_results(criterion_dir):
    """Every benchmark under criterion_dir: (benchmark.json, estimates.json, mtime)."""
    out = []
    for dirpath, _, files in os.walk(criterion_dir):
        if os.path.basename(dirpath) != "new" or "estimates.json" not in files:
            continue
        if "benchmark.json" not in files:
            continue
        with open(os.path.join(dirpath, "benchmark.json")) as f:
            meta = json.load(f)
        path = os.path.join(dirpath, "estimates.json")
        with open(path) as f:
            est = json.load(f)
        out.append((meta, est, os.path.getmtime(path)))
    return out


def fmt_time(ns):
    """A duration in nanoseconds with three significant digits and a unit."""
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("us", 1e3)):
        if ns >= scale:
            return "{} {}".format(sig3(ns / scale), unit)
    return "{} ns".format(sig3(ns))


def sig3(v):
    if v >= 100:
        return "{:.0f}".format(v)
    if v >= 10:
        return "{:.1f}".format(v)
    return "{:.2f}".format(v)


def natural_key(text):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def throughput(meta, mean_ns, unit):
    """Throughput per second at the mean, from criterion's declared throughput."""
    tp = meta.get("throughput")
    if not tp or mean_ns <= 0:
        return ""
    kind, amount = next(iter(tp.items()))
    per_s = amount / (mean_ns * 1e-9)
    label = unit or {"Elements": "elements/s", "Bytes": "bytes/s"}.get(kind, kind + "/s")
    return "{} {}".format(sig3(per_s) if per_s < 1000 else "{:,.0f}".format(per_s), label)


def render_table(results, unit):
    has_tp = any(meta.get("throughput") for meta, _, _ in results)
    head = "| benchmark | mean | 95 % interval |" + (" throughput |" if has_tp else "")
    rule = "| --- | --- | --- |" + (" --- |" if has_tp else "")
    lines = [head, rule]
    for meta, est, _ in sorted(results, key=lambda r: natural_key(r[0]["full_id"])):
        mean = est["mean"]
        ci = mean["confidence_interval"]
        row = "| `{}` | {} | {} to {} |".format(
            meta["full_id"],
            fmt_time(mean["point_estimate"]),
            fmt_time(ci["lower_bound"]),
            fmt_time(ci["upper_bound"]),
        )
        if has_tp:
            row += " {} |".format(throughput(meta, mean["point_estimate"], unit))
        lines.append(row)
    return lines


def render_figures(figures):
    lines = []
    if figures.get("caption"):
        lines += [figures["caption"], ""]
    cols = figures["columns"]
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|" + " --- |" * len(cols))
    for row in figures["rows"]:
        lines.append("| " + " | ".join(str(v) for v in row) + " |")
    return lines


NET_CURVE_LINE = re.compile(
    r"net_curve R = (\d+): (\d+) elements, (\d+) free nodes, (\d+) angles, "
    r"(\d+) factorisations \(([\d.]+) per angle\)"
)


def net_curve_figures(log_path):
    """The solver figures net_curve prints on stderr, as a figures table."""
    rows = []
    with open(log_path) as f:
        for line in f:
            m = NET_CURVE_LINE.search(line)
            if m:
                rows.append(list(m.groups()))
    if not rows:
        return None
    return {
        "caption": "Solver figures of one curve per net, as the bench prints them:",
        "columns": ["rings", "elements", "free nodes", "angles", "factorisations", "per angle"],
        "rows": rows,
    }


def render_block(name, results, figures, figures_mtime, host, note=None):
    """The generated block of one bench: its criterion table and its printed figures."""
    info = BENCHES.get(name, {})
    stamp = max([mtime for _, _, mtime in results] + [figures_mtime])
    date = datetime.datetime.fromtimestamp(stamp, datetime.timezone.utc)
    source = "criterion's output" if results else "the figures file"
    lines = [
        "Generated by `scripts/bench-report.py` from {} of `cargo bench --bench {}`, "
        "run {} on {}.".format(source, name, date.strftime("%Y-%m-%d %H:%M UTC"), host),
        "",
    ]
    if note:
        lines[0] = lines[0][:-1] + " ({}).".format(note)
    if results:
        lines += render_table(results, info.get("throughput_unit"))
    if figures:
        if results:
            lines.append("")
        lines += render_figures(figures)
    return lines


def replace_block(text, name, body):
    begin, end = BEGIN.format(name), END.format(name)
    i, j = text.find(begin), text.find(end)
    if i < 0 or j < i:
        raise SystemExit("no {} ... {} markers in the report".format(begin, end))
    return text[: i + len(begin)] + "\n" + "\n".join(body) + "\n" + text[j:]


def generate(root, report, net_curve_log=None, host=None, note=None, only=None, target=None):
    """Rewrites the report's blocks of every bench with results; returns their names.
    `target` is cargo's target directory (default: `$CARGO_TARGET_DIR`, else `root/target`)."""
    owner = bench_ids(os.path.join(root, "benches"))
    per_bench = {}
    target = target or os.environ.get("CARGO_TARGET_DIR") or os.path.join(root, "target")
    for meta, est, mtime in load_results(os.path.join(target, "criterion")):
        bench = owner.get(meta.get("group_id"))
        if bench is None:
            print("bench-report: no bench defines {}".format(meta.get("full_id")), file=sys.stderr)
            continue
        per_bench.setdefault(bench, []).append((meta, est, mtime))
    with open(report) as f:
        text = f.read()
    host = host or machine()
    figures_dir = os.path.join(target, "bench-figures")
    figures = {}
    if os.path.isdir(figures_dir):
        for file in sorted(os.listdir(figures_dir)):
            if file.endswith(".json"):
                path = os.path.join(figures_dir, file)
                with open(path) as f:
                    figures[file[:-5]] = (json.load(f), os.path.getmtime(path))
    if net_curve_log and "net_curve" not in figures:
        parsed = net_curve_figures(net_curve_log)
        if parsed:
            figures["net_curve"] = (parsed, os.path.getmtime(net_curve_log))
    names = sorted(set(per_bench) | set(figures))
    if only:
        names = [n for n in names if n in only]
    for name in names:
        results = per_bench.get(name, [])
        extra, extra_mtime = figures.get(name, (None, 0.0))
        body = render_block(name, results, extra, extra_mtime, host, note)
        text = replace_block(text, name, body)
    with open(report, "w") as f:
        f.write(text)
    return names


def self_test():
    """Builds a criterion tree and a report in a temporary directory and checks the output."""
    with tempfile.TemporaryDirectory() as tmp:
        os.makedirs(os.path.join(tmp, "benches"))
        with open(os.path.join(tmp, "benches", "run.rs"), "w") as f:
            f.write('c.bench_function("paper", |b| ..);\nlet g = c.benchmark_group("samples");\n')
        with open(os.path.join(tmp, "benches", "scale_out.rs"), "w") as f:
            f.write('let g = c.benchmark_group("throughput");\n')

        def put(group, function, value, mean, lower, upper, tp=None):
            parts = [group] + [p for p in (function, value) if p]
            d = os.path.join(tmp, "target", "criterion", *parts, "new")
            os.makedirs(d)
            full = "/".join(parts)
            with open(os.path.join(d, "benchmark.json"), "w") as f:
                json.dump({"group_id": group, "function_id": function, "value_str": value,
                           "throughput": tp, "full_id": full, "directory_name": full}, f)
            with open(os.path.join(d, "estimates.json"), "w") as f:
                json.dump({"mean": {"point_estimate": mean, "standard_error": 1.0,
                                    "confidence_interval": {"confidence_level": 0.95,
                                                            "lower_bound": lower,
                                                            "upper_bound": upper}}}, f)

        os.makedirs(os.path.join(tmp, "target", "bench-figures"))
        with open(os.path.join(tmp, "target", "bench-figures", "rest_load.json"), "w") as f:
            json.dump({"columns": ["what", "p99"], "rows": [["summary", "0.5 ms"]]}, f)
        put("paper", None, None, 2.345e6, 2.3e6, 2.4e6)
        put("samples", None, "100001", 1.5e9, 1.4e9, 1.6e9)
        put("samples", None, "1001", 950.0, 940.0, 960.0)
        put("throughput", "2_instances", None, 2.0e9, 1.9e9, 2.1e9, {"Elements": 60})
        report = os.path.join(tmp, "benchmarks.md")
        keep = "hand-written text outside the markers"
        with open(report, "w") as f:
            f.write("\n".join([keep, BEGIN.format("run"), "old", END.format("run"),
                               BEGIN.format("scale_out"), END.format("scale_out"),
                               BEGIN.format("net_curve"), "untouched", END.format("net_curve"),
                               BEGIN.format("rest_load"), END.format("rest_load"),
                               ""]))
        done = generate(tmp, report, host="test machine", target=os.path.join(tmp, "target"))
        with open(report) as f:
            out = f.read()
    checks = [
        (done == ["rest_load", "run", "scale_out"], "benches with results: {}".format(done)),
        ("| summary | 0.5 ms |" in out, "a figures file rendered"),
        (keep in out, "text outside the markers kept"),
        ("old" not in out, "the old block replaced"),
        ("untouched" in out, "a bench without results left as it is"),
        ("| `paper` | 2.35 ms | 2.30 ms to 2.40 ms |" in out, "mean and interval in ms"),
        ("| `samples/1001` | 950 ns | 940 ns to 960 ns |" in out, "nanoseconds"),
        ("| `samples/100001` | 1.50 s | 1.40 s to 1.60 s |" in out, "seconds"),
        (out.index("samples/1001`") < out.index("samples/100001`"), "natural order"),
        ("| 30.0 jobs/s |" in out, "throughput: 60 jobs in 2 s"),
        ("on test machine" in out, "the machine"),
        ("`cargo bench --bench run`" in out, "the command"),
        (fmt_time(59.94e3) == "59.9 us", "microseconds"),
    ]
    failed = [what for ok, what in checks if not ok]
    for what in failed:
        print("self-test failed: " + what, file=sys.stderr)
    print("bench-report self-test: {} of {} checks passed".format(len(checks) - len(failed),
                                                                 len(checks)))
    return 1 if failed else 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--report", default=os.path.join(ROOT, "docs", "benchmarks.md"))
    parser.add_argument("--net-curve-log", help="stderr of `cargo bench --bench net_curve`")
    parser.add_argument("--bench", action="append", help="only this bench's block (repeatable)")
    parser.add_argument("--note", help="a remark on the run, e.g. the machine's load")
    parser.add_argument("--self-test", action="store_true")
    args = parser.parse_args()
    if args.self_test:
        return self_test()
    done = generate(ROOT, args.report, args.net_curve_log, note=args.note, only=args.bench)
    if not done:
        print("bench-report: no criterion results under target/criterion", file=sys.stderr)
        return 1
    print("bench-report: wrote the tables of {} in {}".format(", ".join(done), args.report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
