"""Paper Table 10 from a closed-loop trace: the time-varying Frobenius norms of the learned social
blocks per neighbour slot, one row per second, over the seconds around the ego's first lane
change in a `mpcformer replay --trace` CSV of a `mpcformer` episode.

    python -m scripts.model.table10 --trace out/t10/trace.csv [--seconds 6] [--out out/t10/table10.md]

The window starts `--before` seconds (default 1) before the first step at which the ego is in
another lane than where it started (the trace's `lane` column, the lane Rust's metrics count lane
changes by: no lane geometry here); each row is the mean of the norms of the slots' occupants over
that second ('-' where the slot was empty all second). Columns FV..RRV as in the paper (the
trace's `norm_<slot>` columns, in its order); a slot's occupant can change within the window.
"""

import argparse
import csv
import math

# The paper's columns; a trace's slots (its `norm_<slot>` columns) must be these, in this order.
SLOTS = ["fv", "rv", "lfv", "lrv", "rfv", "rrv"]
PAPER = [
    [1.05, 0.41, 0.33, None, None, 0.40],
    [1.21, 0.36, 0.32, 0.29, 0.36, 0.71],
    [1.29, 0.36, 0.33, 0.28, 0.35, 0.65],
    [0.65, 0.37, 0.99, 0.29, 0.36, 0.76],
    [0.43, 0.36, 0.32, 0.28, 0.35, 0.85],
    [0.37, 0.48, 0.35, 0.28, None, None],
]


def read(path):
    """The trace's rows; a trace without the `lane` column or without the paper's slots is refused."""
    with open(path) as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = reader.fieldnames or []
    if "lane" not in header:
        raise ValueError(f"{path}: no `lane` column (the ego's lane); write the trace with this version's `mpcformer replay --trace`")
    slots = [c[len("norm_"):] for c in header if c.startswith("norm_")]
    if slots != SLOTS:
        raise ValueError(f"{path}: the trace's slots {slots} are not the paper's {SLOTS}")
    return rows


def first_lane_change(rows):
    """The time (s) of the first row whose lane is not the first row's (None: no change)."""
    lane0 = rows[0]["lane"]
    for r in rows:
        if r["lane"] != lane0:
            return float(r["time_s"])
    return None


def table(rows, start_s, seconds):
    """Per second from start_s: mean norm per slot over the steps where the slot was occupied."""
    out = []
    for sec in range(seconds):
        lo, hi = start_s + sec, start_s + sec + 1
        cells = []
        for slot in SLOTS:
            vals = [float(r[f"norm_{slot}"]) for r in rows
                    if lo <= float(r["time_s"]) < hi and r[slot] and r[f"norm_{slot}"] not in ("", "nan", "NaN")]
            vals = [v for v in vals if math.isfinite(v)]
            cells.append(sum(vals) / len(vals) if vals else None)
        out.append(cells)
    return out


def markdown(rows_by_second, start_s, lane_change_s, trace):
    def cell(v):
        return "-" if v is None else f"{v:.2f}"

    md = [f"Trace `{trace}`: the ego's first lane change (into the next lane) at t = {lane_change_s:.1f} s; "
          f"rows from t = {start_s:.1f} s.", "",
          "| | FV | RV | LFV | LRV | RFV | RRV | paper FV | RV | LFV | LRV | RFV | RRV |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for i, cells in enumerate(rows_by_second):
        paper = PAPER[i] if i < len(PAPER) else [None] * 6
        md.append(f"| Time@{i + 1}s | " + " | ".join(cell(v) for v in cells) + " | "
                  + " | ".join(cell(v) for v in paper) + " |")
    return "\n".join(md) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description="Paper Table 10 from a `mpcformer replay --trace` CSV.")
    ap.add_argument("--trace", required=True)
    ap.add_argument("--seconds", type=int, default=6)
    ap.add_argument("--before", type=float, default=1.0, help="seconds before the lane change where the table starts")
    ap.add_argument("--out", help="write the Markdown table here too")
    a = ap.parse_args(argv)
    rows = read(a.trace)
    lc = first_lane_change(rows)
    if lc is None:
        raise SystemExit(f"{a.trace}: the ego never leaves its first lane; no lane change to explain")
    start = max(float(rows[0]["time_s"]), lc - a.before)
    md = markdown(table(rows, start, a.seconds), start, lc, a.trace)
    print(md, end="")
    if a.out:
        with open(a.out, "w") as f:
            f.write(md)


if __name__ == "__main__":
    main()
