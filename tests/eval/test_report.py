import csv
import re

import numpy as np
import pytest
from matplotlib import image

from omninav_jax.eval import metrics, report, sweep
from omninav_jax.text import vocabulary
from reference import eval_metrics as ref


def _rows(n, task=0, num_subtasks=1):
    S = metrics.MAX_SUBTASKS
    z = np.zeros(n, bool)
    return {"method": np.zeros(n, np.int32), "episode": np.arange(n, dtype=np.int32),
            "task": np.full(n, task, np.int32), "level": np.zeros(n, np.int32),
            "num_subtasks": np.full(n, num_subtasks, np.int32), "success": np.zeros((n, S), bool),
            "d0": np.zeros((n, S), np.float32), "path_length": np.zeros((n, S), np.float32),
            "steps": np.zeros((n, S), np.int32), "align_reached": z.copy(), "aligned": z.copy(),
            "grasp_reached": z.copy(), "grasped": z.copy(), "place_reached": z.copy(), "placed": z.copy(),
            "anomalies": np.zeros(n, np.float32), "resolved": np.zeros(n, np.float32), "overflow": z.copy(),
            "d_end": np.zeros((n, S), np.float32), "soft_spl": np.zeros((n, S), np.float32),
            "stopped": np.zeros((n, S), bool), "stop_reason": np.where(np.arange(S) < num_subtasks, 3, -1)
            .astype(np.int32)[None].repeat(n, 0), "stop_category": np.full((n, S), -1, np.int32),
            "stop_dist": np.full((n, S), np.nan, np.float32),
            "house": np.arange(n, dtype=np.int32) % 4, "capacity": np.zeros(n, np.int32),
            "pp_reason": np.full(n, -1, np.int32)}


def _cat(*tables):
    return {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}


def _objectnav():
    """Method a: 5 / 8 successes, SPL values [1, 1, 1, .5, .5, 0, 0, 0], SoftSPL [1, 1, 1, .5, .5, 1/3, 0, 0]
    (row 5 ended halfway: d_end 1 of d0 2, path 3); method b: 2 / 8, SPL = SoftSPL [1, 1, 0 x 6]."""
    a, b = _rows(8), _rows(8)
    b["method"][:] = 1
    a["d0"][:, 0] = b["d0"][:, 0] = 2.0
    a["success"][:5, 0] = True
    a["path_length"][:, 0] = [2, 2, 2, 4, 4, 3, 3, 3]
    b["success"][:2, 0] = True
    b["path_length"][:, 0] = 2.0
    a["overflow"][3] = True
    a["capacity"][3] = 1 | 8                                     # memory and detections
    a["d_end"][5:, 0] = [1.0, 2.0, 2.0]
    b["d_end"][2:, 0] = 2.0
    for t in (a, b):
        t["soft_spl"][:, 0] = ref.soft_spl(t["success"][:, 0], t["d0"][:, 0], t["d_end"][:, 0],
                                           t["path_length"][:, 0])
        t["stopped"][:, 0] = t["success"][:, 0]
        t["stop_reason"][:, 0] = np.where(t["success"][:, 0], 0, 3)
    return _cat(a, b)


def test_objectnav_markdown_has_the_hand_computed_numbers():
    t = report.tables(_objectnav(), ["a", "b"], {"task": "objectnav", "name": "on"})
    md = report.markdown(t)
    # SR a: Wilson(5, 8) = [0.306, 0.863]. SPL a: mean 0.5, s = sqrt(1.5 / 7) = 0.4629,
    # 1.959964 * 0.4629 / sqrt(8) = 0.3208 -> [0.18, 0.82]. SR b: Wilson(2, 8) = [0.071, 0.591];
    # SPL b: mean 0.25, same s -> [0.25 - 0.32 clipped to 0, 0.57].
    # SoftSPL a: mean 13/24 = 0.5417, s = 0.4247, h = 0.2944 -> [0.25, 0.84]; b equals its SPL.
    assert "| method | n | SR | SPL | SoftSPL | SR (houses) | overflow |" in md
    # (houses): episode e lives in house e % 4 (_rows); the point is the pooled SR, its interval a bootstrap
    assert re.search(r"\| a \| 8 \| 0.625 \[0.31, 0.86\] \| 0.500 \[0.18, 0.82\] \| 0.542 \[0.25, 0.84\] \| "
                     r"0.625 \[0\.\d\d, [01]\.\d\d\] \(h=4\) \| 1 \|", md)
    assert re.search(r"\| b \| 8 \| 0.250 \[0.07, 0.59\] \| 0.250 \[0.00, 0.57\] \| 0.250 \[0.00, 0.57\] \| "
                     r"0.250 \[0\.\d\d, 0\.\d\d\] \(h=4\) \| 0 \|", md)
    assert "Wilson" in md and "1.96" in md and "Warning:** 1 episode" in md
    assert "rows per kind: memory 1, detections 1)" in md
    # Paired b − a: SR differences [0, 0, -1, -1, -1, 0, 0, 0]: mean -0.375, s = sqrt(15/56) = 0.5175,
    # h = 1.959964 * 0.5175 / sqrt(8) = 0.3586. SPL: [0, 0, -1, -.5, -.5, 0, 0, 0]: mean -0.25,
    # s = sqrt(1 / 7) = 0.3780, h = 0.2619 (an interval with 0 in it).
    assert "| vs a | n | ΔSR | ΔSPL | ΔSR (houses) |" in md
    assert "| b | 8 | -0.375 [-0.734, -0.016] | -0.250 [-0.512, +0.012] | -0.375 [" in md
    assert "resamples houses" in md


def _stops():
    """Method a, 8 subtasks: d0 [1, 2, 4, 5, 7, 10, 13, 20], success [T, F, T, F, F, F, T, F], stop reasons
    success x 3, wrong_stop x 3 (at a chair twice, a table once), give_up, out_of_steps; method b, 2 rows of
    an old store (reason unknown), one a success."""
    a, b = _rows(8), _rows(2)
    b["method"][:] = 1
    a["d0"][:, 0] = [1, 2, 4, 5, 7, 10, 13, 20]
    a["success"][:, 0] = [1, 0, 1, 0, 0, 0, 1, 0]
    a["stop_reason"][:, 0] = [0, 1, 0, 1, 2, 3, 0, 1]
    chair, table = (vocabulary.category_id(c) for c in ("chair", "table"))
    a["stop_category"][[1, 3, 7], 0] = [chair, chair, table]
    a["stop_dist"][[1, 3, 7], 0] = [0.5, 2.0, 3.0]
    a["stopped"][:, 0] = a["stop_reason"][:, 0] <= 1
    b["d0"][:, 0] = [1.0, 4.0]
    b["success"][0, 0] = True
    b["stop_reason"][:] = -1
    return _cat(a, b)


def test_sr_by_start_distance_and_the_failure_breakdown_tables():
    r = _stops()
    md = report.markdown(report.tables(r, ["a", "b"], {"task": "objectnav", "name": "on"}))
    assert "| method | d0 0-3 m | d0 3-6 m | d0 6-9 m | d0 9-12 m | d0 ≥12 m |" in md
    half, none = report.cell(metrics.wilson(1, 2), -1), report.cell(metrics.wilson(0, 1), -1)
    assert half.startswith("0.500 [") and half.endswith("(n=2)") and none.startswith("0.000 [")
    assert f"| a | {half} | {half} | {none} | {none} | {half} |" in md
    one, zero = report.cell(metrics.wilson(1, 1), -1), report.cell(metrics.wilson(0, 1), -1)
    assert f"| b | {one} | {zero} | – (n=0) | – (n=0) | – (n=0) |" in md
    assert "| method | n | success | wrong_stop | wrong stops at | give_up | out_of_steps | unknown |" in md
    assert ("| a | 8 | 0.375 (k=3) | 0.375 (k=3) | chair 0.250, table 0.125 | 0.125 (k=1) | 0.125 (k=1) | "
            "0.000 (k=0) |") in md
    assert "| b | 2 | 0.000 (k=0) | 0.000 (k=0) | – | 0.000 (k=0) | 0.000 (k=0) | 1.000 (k=2) |" in md
    assert "SR by start distance" in md and "out_of_steps, the step budget ran out" in md


def test_the_failure_table_has_no_unknown_column_without_old_rows():
    r = _stops()
    keep = r["method"] == 0
    cols, rows = report.failure_table({k: v[keep] for k, v in r.items()}, ["a"])
    assert cols[-1] == "out_of_steps" and len(rows[0]) == len(cols)
    b = metrics.failure_breakdown(r, 0, top=1)
    assert b["n"] == 8 and b["wrong_categories"] == [(vocabulary.category_id("chair"), 2)]
    assert b["counts"] == {"success": 3, "wrong_stop": 3, "give_up": 1, "out_of_steps": 1, "unknown": 0}


def test_csv_parses_back_to_the_summary_numbers(tmp_path):
    r = _objectnav()
    paths = report.write(tmp_path, r, ["a", "b"], {"task": "objectnav", "name": "on"})
    assert [p.name for p in paths] == ["results.md", "results.csv", "per_subtask.png", "results.parquet"]
    summary = metrics.summarize(r, ["a", "b"])
    with open(tmp_path / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [row["method"] for row in rows] == ["a", "b"]
    for row in rows:
        m = summary[row["method"]]
        assert int(row["n"]) == 8 and int(row["overflow"]) == m["overflow"]
        for k in ("SR", "SPL", "SoftSPL"):
            assert [float(row[k + suf]) for suf in ("", "_lo", "_hi", "_n")] == \
                [m[k].point, m[k].lo, m[k].hi, m[k].n]
        h = metrics.house_bootstrap(r, ["a", "b"].index(row["method"]), "SR")
        assert [float(row["SR_houses" + suf]) for suf in ("", "_lo", "_hi", "_n")] == [h.point, h.lo, h.hi, h.n]
    assert float(rows[0]["SR"]) == 0.625 and float(rows[1]["SPL"]) == 0.25


def test_dynamic_adds_per_subtask_columns():
    rng = np.random.default_rng(0)
    r = ref.random_results(rng, methods=2, episodes=12, task=2, subtasks=(4, 4))
    t = report.tables(r, ["omninav", "omninav*"], {"task": "dynamic"})
    assert t.md_columns == ["method", "n", "SR", "SPL", "SoftSPL", "SR 1", "SPL 1", "SR 2", "SPL 2", "SR 3", "SPL 3",
                            "SR 4", "SPL 4", "SR (houses)", "overflow"]
    row = t.md_rows[1]
    sel = r["method"] == 1
    p, lo, hi = ref.wilson(int(r["success"][sel, 2].sum()), 12)
    assert row[t.md_columns.index("SR 3")] == f"{p:.3f} [{lo:.2f}, {hi:.2f}]"
    k = int(r["success"][sel].sum())
    p, lo, hi = ref.wilson(k, 48)
    assert row[2] == f"{p:.3f} [{lo:.2f}, {hi:.2f}] (n=48)"  # pooled over 4 subtasks x 12 episodes


def test_pickplace_columns_and_numbers():
    r = _rows(6, task=3)
    r["level"][:] = [1, 1, 2, 2, 3, 3]
    r["align_reached"][:] = True
    r["aligned"][:] = [1, 1, 1, 1, 1, 0]
    r["grasp_reached"][:] = r["aligned"]
    r["grasped"][:] = [1, 1, 1, 0, 1, 0]
    r["place_reached"][:] = r["grasped"]
    r["placed"][:] = [1, 1, 0, 0, 1, 0]
    r["anomalies"][:] = [0, 2, 1, 1, 0, 0]
    r["resolved"][:] = [0, 2, 1, 0, 0, 0]
    t = report.tables(r, ["omninav"], {"task": "pickplace", "levels": [1, 2, 3]})
    assert t.md_columns == ["method", "n", "SR L1", "SR L2", "SR L3", "SR", "SSR align", "SSR grasp",
                            "SSR place", "RR", "PP_SR (houses)", "overflow"]

    def w(k, n, tag=True):
        p, lo, hi = ref.wilson(k, n)
        return f"{p:.3f} [{lo:.2f}, {hi:.2f}]" + (f" (n={n})" if tag else "")

    assert t.md_rows[0] == ["omninav", "6", w(2, 2), w(0, 2), w(1, 2), w(3, 6, False), w(5, 6, False),
                            w(4, 5), w(3, 4), w(3, 4), t.md_rows[0][-2], "0"]
    assert t.md_rows[0][-2].startswith("0.500 [") and t.md_rows[0][-2].endswith("(h=4)")
    assert t.md_rows[0][2] == "1.000 [0.34, 1.00] (n=2)"


def test_empty_method_and_levels_subset():
    r = _objectnav()
    t = report.tables(r, ["a", "b", "never_ran"], {"task": "objectnav"})
    assert t.md_rows[2] == ["never_ran", "0", "– (n=0)", "– (n=0)", "– (n=0)", "n/a", "0"]
    r = _rows(4, task=3)
    r["level"][:] = 2
    t = report.tables(r, ["x"], {"task": "pickplace", "levels": [2]})
    assert t.md_columns[2:4] == ["SR L2", "SR"]
    with pytest.raises(ValueError, match=r"config\['task'\] must be one of"):
        report.tables(r, ["x"], {"task": "nav"})


def _check_png(path):
    img = image.imread(path)
    assert img.shape[:2] == (350, 800)  # report._FIG_SIZE at report._DPI
    assert float(img[..., :3].var()) > 0.0  # not blank
    # bars in the default colour cycle: C0 (#1f77b4) and C1 (#ff7f0e) pixels are present
    rgb = (img[..., :3] * 255).round().astype(int).reshape(-1, 3)
    for colour in ([0x1f, 0x77, 0xb4], [0xff, 0x7f, 0x0e]):
        assert (np.abs(rgb - colour).sum(axis=1) <= 6).sum() > 200, colour


@pytest.mark.parametrize("task", ["objectnav", "dynamic", "pickplace"])
def test_plots_are_images_with_bars(tmp_path, task):
    rng = np.random.default_rng(1)
    tid = metrics.TASKS.index(task)
    subtasks = (4, 4) if task == "dynamic" else (1, 1)
    r = ref.random_results(rng, methods=2, episodes=10, task=tid, subtasks=subtasks)
    cfg = {"task": task, "name": task, "levels": [1, 2, 3]}
    paths = report.write(tmp_path, r, ["omninav", "base"], cfg)
    names = [p.name for p in paths]
    assert names[:3] == ["results.md", "results.csv", "per_subtask.png"]
    assert ("success_by_level.png" in names) == (task == "pickplace")
    for p in paths:
        assert p.stat().st_size > 0
        if p.suffix == ".png":
            _check_png(p)


def test_lambda_curves_are_one_line_per_method(tmp_path):
    rng = np.random.default_rng(2)
    r = ref.random_results(rng, methods=2, episodes=10)
    summary = metrics.summarize(r, ["a", "b"])
    curves = {"omninav": [(0.0, summary["a"]), (0.5, summary["b"]), (1.0, summary["a"])],
              "nearest_frontier": [(1.0, summary["b"]), (0.0, summary["b"])]}
    _check_png(report.plot_curves(curves, "params.search.lam", tmp_path / "curves.png"))
    assert sweep.curve_key({"params.search.lam": [0, 0.5]}) == "params.search.lam"
    assert sweep.curve_key({"params.search.lam": [0.5]}) is None                       # one point: no curve
    assert sweep.curve_key({"world.head": [[64, 48], [32, 24]]}) is None
    assert sweep.curve_key({"params.search.lam": [0, 1], "episodes": [2, 3]}) is None


def _wandb_records(path):
    """Records of a .wandb file (LevelDB log format: 32 KiB blocks of crc32c(4) length(2) type(1) data;
    types 1 full, 2 first, 3 middle, 4 last), parsed as wandb Record protobufs."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    block, pos, buf, out = 32768, 7, b"", []
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is zero padding
            pos += block - pos % block
            continue
        length, kind = int.from_bytes(data[pos + 4:pos + 6], "little"), data[pos + 6]
        buf += data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):
            rec = pb.Record()
            rec.ParseFromString(buf)
            out.append(rec)
            buf = b""
    return out


def test_a_processs_first_wandb_run_is_complete_on_return(tmp_path):
    """The first run of a fresh process: `log_run` returns only once its transaction log is written.
    wandb 0.31's finish() sometimes returned while the .wandb file held only its 7-byte header (a race:
    seen once in CI and once in ~10 tries here), which `log_run`'s teardown now waits out."""
    import subprocess
    import sys
    from pathlib import Path

    code = (f"import sys; sys.path[:0] = {[str(Path(__file__).parent), str(Path(__file__).parents[1])]!r}\n"
            "import test_report as tr\n"
            "from omninav_jax.eval import logging as L, report\n"
            "cfg = {'task': 'objectnav', 'name': 'on', 'wandb': {'mode': 'offline', 'project': 'p'}}\n"
            "r = tr._objectnav()\n"
            f"d = L.log_run(cfg, r, ['a', 'b'], report.tables(r, ['a', 'b'], cfg), {str(tmp_path)!r})\n"
            "(f,) = d.glob('run-*.wandb')\n"
            "print(sorted({rec.WhichOneof('record_type') for rec in tr._wandb_records(f)}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    kinds = eval(out.strip().splitlines()[-1])
    assert {"run", "summary", "history", "exit"} <= set(kinds), kinds


def test_wandb_offline_run_holds_summary_and_table(tmp_path):
    import json

    from omninav_jax.eval import logging as eval_logging

    r = _objectnav()
    cfg = {"task": "objectnav", "name": "on", "wandb": {"mode": "offline", "project": "p", "group": None}}
    t = report.tables(r, ["a", "b"], cfg)
    run_dir = eval_logging.log_run(cfg, r, ["a", "b"], t, tmp_path)
    assert run_dir.parent == tmp_path / "wandb" and run_dir.name.startswith("offline-run-")
    (wandb_file,) = run_dir.glob("run-*.wandb")
    summary, run = {}, None
    for rec in _wandb_records(wandb_file):
        kind = rec.WhichOneof("record_type")
        if kind == "summary":
            summary.update({i.key: json.loads(i.value_json) for i in rec.summary.update})
        elif kind == "run":
            run = rec.run
    assert run.run_group == "on" and run.display_name == "on" and run.project == "p"
    assert summary["a/SR"] == 0.625 and summary["a/SR_n"] == 8 and summary["b/SPL"] == 0.25
    assert summary["rows"] == 16
    assert summary["a/SR_lo"] == pytest.approx(ref.wilson(5, 8)[1]) and summary["a/overflow"] == 1
    (table,) = run_dir.glob("files/media/table/results_*.table.json")
    logged = json.loads(table.read_text())
    assert logged["columns"] == t.csv_columns and logged["data"][0][:3] == ["a", 8, 0.625]
    off = {**cfg, "wandb": {"mode": "disabled"}}
    assert eval_logging.log_run(off, r, ["a", "b"], t, tmp_path / "d") is None
    assert not (tmp_path / "d").exists()
    with pytest.raises(ValueError, match="tables are for methods"):
        eval_logging.log_run(cfg, r, ["a", "c"], t, tmp_path / "e")


def test_wandb_run_has_the_store_id_chunk_history_plots_and_the_episode_media(tmp_path):
    import json

    from omninav_jax.eval import logging as eval_logging

    r = _objectnav()
    cfg = {"task": "objectnav", "name": "on", "wandb": {"mode": "offline", "project": "p", "group": None}}
    t = report.tables(r, ["a", "b"], cfg)
    # chunks in write order: episodes 0-3 of both methods, then 4-7
    first = {k: v[np.isin(r["episode"], range(4))] for k, v in r.items()}
    second = {k: v[~np.isin(r["episode"], range(4))] for k, v in r.items()}
    hist = eval_logging.chunk_history([first, second], ["a", "b"])
    assert hist == [{"rows": 8, "a/SR": 1.0, "b/SR": 0.5}, {"rows": 16, "a/SR": 0.625, "b/SR": 0.25}]
    pngs = report.write(tmp_path / "rep", r, ["a", "b"], cfg)
    rid = eval_logging.run_id("ABCDEF0123456789ffff")
    assert rid == "omninav-abcdef0123456789"
    d = eval_logging.log_run(cfg, r, ["a", "b"], t, tmp_path, rid=rid, history=hist,
                             images=[p for p in pngs if p.suffix == ".png"])
    assert d.name.endswith(rid)
    recs = _wandb_records(next(d.glob("run-*.wandb")))
    run = next(x.run for x in recs if x.WhichOneof("record_type") == "run")
    assert run.run_id == rid
    steps = [{i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in x.history.item} for x in recs
             if x.WhichOneof("record_type") == "history"]
    assert [s_["rows"] for s_ in steps if "rows" in s_] == [8, 16]
    assert list(d.glob("files/media/images/plots/per_subtask*.png"))
    # a later episode video and picture land in the same run id
    gif = tmp_path / "ep.gif"
    from PIL import Image

    Image.new("RGB", (8, 8), (200, 10, 10)).save(gif)
    m = eval_logging.log_media(cfg, tmp_path, rid, video=gif, images=[pngs[2]])
    assert rid in m.name and list(m.glob("files/media/videos/episode/*.gif"))


def test_parquet_round_trip_one_row_per_real_subtask(tmp_path):
    """pyarrow reads results.parquet back: string method and task names, one row per real subtask, the
    npz results' values (spl from metrics.spl, episode fields repeated on each subtask row)."""
    import pyarrow.parquet as pq

    r = ref.random_results(np.random.default_rng(3), methods=2, episodes=7, task=2, subtasks=(1, 4))
    names = ["omninav", "omninav*"]
    paths = report.write(tmp_path, r, names, {"task": "dynamic", "name": "d"})
    assert paths[-1] == tmp_path / "results.parquet"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]      # renamed into place
    t = pq.read_table(tmp_path / "results.parquet")
    assert t.schema.field("method").type == "string" and t.schema.field("task").type == "string"
    rows = t.to_pylist()
    assert len(rows) == int(r["num_subtasks"].sum())
    seen = set()
    for row in rows:
        i = int(np.flatnonzero((r["episode"] == row["episode"]) & (r["method"] == names.index(row["method"])))[0])
        s = row["subtask"]
        assert 0 <= s < r["num_subtasks"][i] and (i, s) not in seen
        seen.add((i, s))
        assert row["task"] == "dynamic" and row["level"] == r["level"][i]
        for f in ("success", "d0", "d_end", "path_length", "steps", "soft_spl", "stopped"):
            assert row[f] == r[f][i, s], f
        why, cat, dist = r["stop_reason"][i, s], r["stop_category"][i, s], r["stop_dist"][i, s]
        assert row["stop_reason"] == (metrics.STOP_REASONS[why] if why >= 0 else "unknown")
        assert row["stop_category"] == (vocabulary.CATEGORIES[cat] if cat >= 0 else None)
        assert row["stop_dist"] == dist or (np.isnan(dist) and np.isnan(row["stop_dist"]))
        assert row["spl"] == ref.spl([r["success"][i, s]], [r["d0"][i, s]], [r["path_length"][i, s]])[0]
        for f in report.EPISODE_FIELDS:
            assert row[f] == r[f][i], f
    keys = [(row["episode"], names.index(row["method"]), row["subtask"]) for row in rows]
    assert keys == sorted(keys)


def test_to_table_reads_in_pandas_style_groupby():
    """The table answers a question without the method index: SoftSPL per method equals the summary's."""
    r = _objectnav()
    t = report.to_table(r, ["a", "b"])
    m, soft = t.column("method").to_pylist(), np.asarray(t.column("soft_spl"))
    summary = metrics.summarize(r, ["a", "b"])
    for name in ("a", "b"):
        assert np.mean(soft[np.asarray(m) == name]) == pytest.approx(summary[name]["SoftSPL"].point)


def test_pickplace_failure_breakdown_per_method_and_level():
    r = _rows(6, task=3)
    r["level"][:] = [1, 1, 2, 2, 3, 3]
    r["align_reached"][:] = r["aligned"][:] = True
    r["grasp_reached"][:] = r["grasped"][:] = r["place_reached"][:] = True
    r["placed"][:] = [1, 0, 0, 0, 1, 0]
    r["pp_reason"][:] = [metrics.PP_SUCCESS, metrics.PP_GRASP_MISSED, metrics.PP_NOT_FOUND, metrics.PP_NOT_FOUND,
                         metrics.PP_SUCCESS, metrics.PP_ALIGN_FAILED]
    t = report.tables(r, ["omninav"], {"task": "pickplace", "levels": [1, 2, 3]})
    assert t.pp_failure_columns == ["method", "level", "n", "success", "not_found", "align_failed", "grasp_missed"]
    by = {row[1]: row for row in t.pp_failure_rows}
    assert by["L1"] == ["omninav", "L1", "2", "0.500 (k=1)", "0.000 (k=0)", "0.000 (k=0)", "0.500 (k=1)"]
    assert by["L2"][4] == "1.000 (k=2)" and by["all"][2] == "6" and by["all"][3] == "0.333 (k=2)"
    md = report.markdown(t)
    assert "| omninav | L3 | 2 |" in md and report.PP_FAILURE_NOTE in md
    nav = report.tables(_rows(4), ["a"], {"task": "objectnav"})
    assert nav.pp_failure_rows == [] and report.PP_FAILURE_NOTE not in report.markdown(nav)
