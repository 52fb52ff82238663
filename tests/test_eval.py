"""eval/eval.py: a tiny sweep writes every file, resumes, and rejects bad arguments up front."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from mars_gym.mapgen import generate
from mars_gym.render import write_png

from .conftest import rooms_map

ROOT = Path(__file__).resolve().parents[1]
EVAL = [sys.executable, str(ROOT / "eval" / "eval.py")]
REQUIRED = {"map", "preset", "agent", "seed", "poses", "completeness", "accuracy", "path_px", "markers_created",
            "markers_abandoned", "pt_s", "nt_s", "tt_s", "terminated", "truncated"}


@pytest.fixture(scope="module")
def maps_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("maps")
    write_png(d / "rooms.png", rooms_map())
    write_png(d / "office.png", generate("office", 100, 140, 1, "map3"))
    return d


def _run(args, timeout=600):
    return subprocess.run(EVAL + args, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow  # whole sweeps in subprocesses
def test_tiny_sweep_writes_every_file_and_resumes(maps_dir, tmp_path):
    out = tmp_path / "res"
    args = ["--maps", str(maps_dir), "--preset", "map3", "--agents", "msp", "zigzag", "--seeds", "2", "--jobs", "2",
            "--out", str(out)]
    first = _run(args)
    assert first.returncode == 0, first.stderr[-2000:]
    with (out / "runs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 2 * 2 and REQUIRED <= set(rows[0])
    # in the order of the sweep (maps, agents, seeds), whichever job finished first
    assert [(r["map"], r["agent"], r["seed"]) for r in rows] == [
        (m, a, s) for m in ("office", "rooms") for a in ("msp", "zigzag") for s in ("0", "1")]
    summary = (out / "summary.md").read_text()
    for heading in ("Table 4", "Table 5", "Table 6", "How sure: poses against msp"):
        assert heading in summary
    # two seeds: the interval is computed; zigzag's row gives its ratio to msp over both maps
    row = next(line for line in summary.splitlines() if line.startswith(f"| {maps_dir.name} | zigzag |"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    lo, hi = (float(v) for v in cells[5].split("-"))
    assert cells[2:4] == ["2", "4"] and lo <= float(cells[4]) <= hi
    assert (out / "figure7.png").stat().st_size > 0
    assert sorted(p.name for p in (out / "maps").glob("*.png")) == [
        "office_msp.png", "office_zigzag.png", "rooms_msp.png", "rooms_zigzag.png"]
    again = _run(args)
    assert again.returncode == 0 and "8 already in" in again.stdout and "0 to do" in again.stdout
    with (out / "runs.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 8


@pytest.mark.slow  # whole sweeps in subprocesses
def test_planner_and_pruning_are_recorded_with_each_run(maps_dir, tmp_path):
    out = tmp_path / "planners"
    args = ["--maps", str(maps_dir / "rooms.png"), "--preset", "map3", "--agents", "ttr", "frontier", "--seeds", "1",
            "--planner", "a5", "astar", "--prune", "on", "--out", str(out)]
    run = _run(args)
    assert run.returncode == 0, run.stderr[-2000:]
    with (out / "runs.csv").open() as fh:
        rows = {r["agent"]: r for r in csv.DictReader(fh)}
    # a MARS agent runs under each planner; frontier plans its own way (A* to point goals), once
    assert set(rows) == {"ttr", "ttr@astar", "frontier"}
    assert (rows["ttr"]["planner"], rows["ttr@astar"]["planner"], rows["frontier"]["planner"]) == ("a5", "astar",
                                                                                                   "astar")
    assert {r["prune"] for r in rows.values()} == {"1"}
    assert rows["ttr"]["settings"] == rows["ttr@astar"]["settings"]  # the label tells the planners apart
    assert "ttr@astar" in (out / "summary.md").read_text()
    assert _run([*args[:-4], "--prune", "maybe", "--out", str(out)]).returncode != 0


@pytest.mark.parametrize("args, message", [
    (["--maps", "/no/such/maps"], "no such file or folder"),
    (["--agents", "msp", "teleport"], "unknown agent 'teleport'"),
    (["--set", "max_range=-1"], "max_range must be a positive number"),
    (["--set", "warp=9"], "unknown preset parameter"),
    (["--preset", "map7"], "unknown; known"),
])
def test_bad_arguments_fail_before_any_run(args, message, tmp_path, maps_dir):
    out = tmp_path / "res"
    maps = [] if "--maps" in args else ["--maps", str(maps_dir / "rooms.png")]  # a small map: the check, not the load
    result = _run(maps + args + ["--out", str(out)], timeout=120)
    assert result.returncode == 2 and message in result.stderr
    assert not out.exists()


def test_agent_bench_times_act_and_step_apart(maps_dir):
    import json

    bench = [sys.executable, str(ROOT / "eval" / "decision_cost.py")]
    done = subprocess.run(bench + ["--map", str(maps_dir / "rooms.png"), "--preset", "map3", "--agents", "msp",
                                   "frontier", "--decisions", "4", "--json"], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    results = json.loads(done.stdout)["results"]
    assert [r["agent"] for r in results] == ["msp", "frontier"]
    for r in results:
        assert r["decisions"] == 4 and r["poses"] > 0 and r["act_s"] > 0 and r["step_s"] > 0
    bad = subprocess.run(bench + ["--agents", "teleport"], capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "unknown agent 'teleport'" in bad.stderr


def test_compare_reports_the_paired_geometric_mean_and_its_interval(tmp_path):
    rows = []
    for m, ratio in (("dungeon_a", 0.5), ("dungeon_b", 0.5), ("houseexpo_c", 2.0)):
        for seed in range(3):
            base = 1000 * (seed + 1)
            for agent, poses in (("msp", base), ("ttr", base * ratio)):
                rows.append({"map": m, "agent": agent, "seed": seed, "poses": poses, "completeness": 99.5,
                             "truncated": "False"})
    rows.append({"map": "houseexpo_c", "agent": "ttr", "seed": 9, "poses": 1, "completeness": 1,
                 "truncated": "True"})  # unpaired: the baseline never ran seed 9, so it is left out
    path = tmp_path / "runs.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    out = subprocess.run([sys.executable, str(ROOT / "eval" / "compare.py"), str(path), "--agent", "ttr",
                          "--baseline", "msp", "--group", "dungeon_", "houseexpo_", "--boot", "500"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = {line.split(" | ")[0].strip("| "): line.split(" | ") for line in out.stdout.splitlines()[2:]}
    assert lines["dungeon_"][3] == "0.500" and lines["dungeon_"][4] == "0.500-0.500" and lines["dungeon_"][5] == "100 %"
    assert lines["houseexpo_"][3] == "2.000"
    assert lines["all"][3] == f"{(0.5 * 0.5 * 2.0) ** (1 / 3):.3f}" and lines["all"][5] == "67 %"
    lo, hi = (float(v) for v in lines["all"][4].split("-"))
    assert lo < 0.63 < hi  # resampling the maps moves the mean: the interval is not a point
    assert lines["all"][-1].startswith("0, 0")  # the unpaired truncated run is not counted


def test_two_sweeps_into_one_folder_lose_no_row(tmp_path):
    from mars_gym.evaluation.report import COLUMNS, merge_runs, read_runs, write_runs
    from mars_gym.evaluation.sweep import run_key

    def row(agent, seed, poses, params=""):
        r = dict.fromkeys(COLUMNS, "")
        r.update(map="rooms", map_digest="d", preset="map3", agent=agent, seed=str(seed), settings="s",
                 agent_params=params, poses=str(poses))
        return r

    path = tmp_path / "runs.csv"
    old_model = row("ppo", 0, 900, params='{"model_sha1": "old"}')
    write_runs(path, [row("msp", 0, 100), old_model])
    # sweep A read both at its start, and runs ppo again with a new model (the old row dropped)
    a_rows = [row("msp", 0, 100)]
    # meanwhile sweep B (other agents) wrote its first row, from what it read
    write_runs(path, [*read_runs(path), row("ttr", 0, 80)])
    a_rows.append(row("ppo", 0, 70, params='{"model_sha1": "new"}'))
    merged = merge_runs(path, a_rows, [old_model], run_key, order=lambda r: r["agent"])
    on_disk = read_runs(path)
    assert on_disk == merged
    assert [(r["agent"], r["poses"]) for r in on_disk] == [("msp", "100"), ("ppo", "70"), ("ttr", "80")]


def test_a_run_records_follow_replan_and_older_runs_files_still_read(maps_dir, tmp_path):
    """``follow_replan`` is part of a run's settings key and of its row; a runs.csv written before
    the column existed reads it as "" (not recorded) and is written back with it, while a file
    that lacks any other column is still refused."""
    from mars_gym.evaluation import cli
    from mars_gym.evaluation.report import COLUMNS, read_runs, write_runs
    from mars_gym.evaluation.sweep import run_task

    for extra, recorded in (([], 0), (["--follow-replan"], 1)):
        args = cli.build_parser().parse_args(["--maps", str(maps_dir / "office.png"), "--preset", "map3",
                                              "--agents", "msp", "--seeds", "1", *extra])
        row = run_task(cli.build_tasks(args)[0][0])
        assert not row["error"] and row["follow_replan"] == recorded and int(row["poses"]) > 0

    path = tmp_path / "runs.csv"
    old_columns = [c for c in COLUMNS if c != "follow_replan"]
    path.write_text(",".join(old_columns) + "\n" + ",".join("1" if c == "poses" else "" for c in old_columns) + "\n")
    rows = read_runs(path)
    assert rows[0]["follow_replan"] == "" and rows[0]["poses"] == "1"
    write_runs(path, rows)
    assert path.read_text().splitlines()[0].split(",") == COLUMNS
    no_pose = [c for c in old_columns if c != "pose"]
    path.write_text(",".join(no_pose) + "\n" + "," * (len(no_pose) - 1) + "\n")
    with pytest.raises(ValueError, match="missing columns"):
        read_runs(path)
