"""scripts.model.table10: per-second norms around the ego's first lane change of a trace."""

import csv

from scripts.model import table10


def write_trace(path):
    cols = ["time_s", "y_m"] + table10.SLOTS + [f"norm_{s}" for s in table10.SLOTS] + ["lane"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for k in range(60):  # 0.1 s steps; the ego crosses half a lane at t = 3.0 s
            t = 0.1 * k
            row = {"time_s": f"{t:.2f}", "y_m": f"{1.83 if t < 2.95 else 3.66:.2f}", "lane": "1" if t < 2.95 else "2"}
            for i, s in enumerate(table10.SLOTS):
                present = s != "rrv" or t >= 3.0
                row[s] = f"veh{i}" if present else ""
                row[f"norm_{s}"] = f"{(i + 1) * (1.0 if t < 3.0 else 2.0):.4f}" if present else "nan"
            w.writerow(row)


def test_rows_per_second_from_one_second_before_the_lane_change(tmp_path):
    p = tmp_path / "trace.csv"
    write_trace(p)
    rows = table10.read(p)
    lc = table10.first_lane_change(rows)
    assert abs(lc - 3.0) < 1e-9
    t = table10.table(rows, lc - 1.0, 3)
    assert t[0][0] == 1.0 and t[0][5] is None  # second 2..3: FV norm 1, RRV empty
    assert t[1][0] == 2.0 and t[1][5] == 12.0
    md = table10.markdown(t, lc - 1.0, lc, "trace.csv")
    assert "| Time@1s | 1.00 | 2.00 | 3.00 | 4.00 | 5.00 | - | 1.05 |" in md


def test_a_trace_without_the_lane_column_is_refused_by_name(tmp_path):
    p = tmp_path / "old.csv"
    p.write_text("time_s,y_m," + ",".join(f"norm_{s}" for s in table10.SLOTS) + "\n0.00,1.83,1,1,1,1,1,1\n")
    try:
        table10.read(p)
    except ValueError as e:
        assert "no `lane` column" in str(e)
    else:
        raise AssertionError("a trace without lanes was read")
