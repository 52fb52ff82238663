"""eval.py's answers: runs keyed by map contents, agent parameters, failures, signals, backends."""

import csv
import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import agents
from agents.base import Agent
from mars_gym.evaluation import cli
from mars_gym.evaluation.stats import Paired, ratio_summary
from mars_gym.mapgen import generate
from mars_gym.render import write_png

ROOT = Path(__file__).resolve().parents[1]
EVAL = [sys.executable, str(ROOT / "eval" / "eval.py")]


def _rows(out: Path) -> list[dict]:
    with (out / "runs.csv").open() as fh:
        return list(csv.DictReader(fh))


def _room(h=60, w=80) -> np.ndarray:
    a = np.zeros((h, w), np.uint8)
    a[5:-5, 5:-5] = 255
    return a


@pytest.fixture(scope="module")
def sites(tmp_path_factory):
    """Two maps both called map.png (map_saver's default name), in two folders."""
    root = tmp_path_factory.mktemp("sites")
    for site, seed in (("siteA", 1), ("siteB", 2)):
        (root / site).mkdir()
        write_png(root / site / "map.png", generate("office", 90, 120, seed, "map3"))
    return root


def test_maps_of_one_file_name_are_two_maps(sites, tmp_path, capsys):
    out = tmp_path / "res"
    args = ["--agents", "msp", "--seeds", "1", "--preset", "map3", "--jobs", "0", "--out", str(out)]
    assert cli.main(["--maps", str(sites / "siteA" / "map.png"), str(sites / "siteB" / "map.png"), *args]) == 0
    rows = _rows(out)
    assert sorted(r["map"] for r in rows) == ["siteA/map", "siteB/map"]
    assert len({r["map_digest"] for r in rows}) == 2
    assert "siteA/map" in (out / "summary.md").read_text()


def test_a_second_map_of_the_same_name_is_run_not_taken_for_the_first(sites, tmp_path, capsys):
    out = tmp_path / "res"
    args = ["--agents", "msp", "--seeds", "1", "--preset", "map3", "--jobs", "0", "--out", str(out)]
    assert cli.main(["--maps", str(sites / "siteB" / "map.png"), *args]) == 0
    capsys.readouterr()
    assert cli.main(["--maps", str(sites / "siteA" / "map.png"), *args]) == 0
    assert "0 already in" in capsys.readouterr().out
    rows = _rows(out)
    assert len(rows) == 2 and len({r["map_digest"] for r in rows}) == 2 and {r["map"] for r in rows} == {"map"}
    table4 = (out / "summary.md").read_text()
    for r in rows:  # one label, two contents: each row of Table 4 says which
        assert f"map ({r['map_digest'][:6]})" in table4


def test_an_edited_map_is_run_again(tmp_path, capsys):
    path = tmp_path / "room.png"
    write_png(path, generate("office", 90, 120, 3, "map3"))
    out = tmp_path / "res"
    args = ["--maps", str(path), "--agents", "msp", "--seeds", "1", "--preset", "map3", "--jobs", "0", "--out",
            str(out)]
    assert cli.main(args) == 0
    write_png(path, generate("office", 90, 120, 4, "map3"))
    capsys.readouterr()
    assert cli.main(args) == 0
    assert "0 already in" in capsys.readouterr().out
    assert len(_rows(out)) == 2


def test_agent_parameters_change_the_run_and_are_recorded(tmp_path):
    out = tmp_path / "res"
    path = tmp_path / "office.png"
    write_png(path, generate("office", 90, 120, 5, "map3"))
    assert cli.main(["--maps", str(path), "--agents", "mst:rho=1", "mst:rho=50", "--seeds", "1", "--preset", "map3",
                     "--jobs", "0", "--out", str(out)]) == 0
    rows = {r["agent"]: r for r in _rows(out)}
    assert set(rows) == {"mst:rho=1", "mst:rho=50"}
    assert rows["mst:rho=1"]["agent_params"] == '{"rho": 1}'
    # rho 1 is a random pick among all markers, rho 50 the nearest: not the same run
    assert rows["mst:rho=1"]["poses"] != rows["mst:rho=50"]["poses"]


@pytest.mark.parametrize("args, message", [
    (["--set", "rho=1"], "belong to the agent"),
    (["--set", "mu=0.01"], "belong to the agent"),
    (["--set", "v_initial=0.02"], "unknown preset parameter"),
    (["--agents", "mst:warp=3"], "agent 'mst' (tournament rule) never reads ['warp']"),
    (["--agents", "mst:rho=0"], "rho must be an integer >= 1"),
    (["--agents", "mst:rho"], "parameters are KEY=VALUE"),
    (["--reference", "ttr", "--agents", "msp"], "--reference 'ttr': not an agent of this sweep"),
])
def test_settings_that_would_change_nothing_are_refused(args, message, tmp_path, capsys):
    out = tmp_path / "res"
    assert cli.main(["--maps", "map1", *args, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_every_entry_point_gives_a_map_the_same_robot(tmp_path):
    import gymnasium as gym

    import mars_gym  # noqa: F401
    from mars_gym.world import World

    assert gym.make("MarsExplore-v0", map=str(ROOT / "mars_gym" / "maps" / "map3.png")).unwrapped.config.name == "map3"
    assert gym.make("MarsExplore-v0", map="map2").unwrapped.config.name == "map2"
    map1 = World.from_file("map1").free.astype(np.uint8) * 255
    assert gym.make("MarsExplore-v0", map=map1).unwrapped.config.name == "map1"  # known by its pixels
    assert gym.make("MarsExplore-v0", map=_room()).unwrapped.config.name == "map2"
    copy = tmp_path / "map1.png"  # a map of its own called map1 is not map1
    write_png(copy, _room())
    assert gym.make("MarsExplore-v0", map=str(copy)).unwrapped.config.name == "map2"
    tasks, _, _ = cli.build_tasks(cli.build_parser().parse_args(
        ["--maps", str(ROOT / "mars_gym" / "maps" / "map3.png"), str(copy), "--agents", "msp", "--seeds", "1"]))
    assert {t.map: t.preset for t in tasks} == {"map3": "map3", "map1": "map2"}
    run = subprocess.run([sys.executable, "-m", "mars_gym", "run", "--map", str(copy), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and "preset map2" in run.stdout


def test_a_map_seen_whole_by_the_first_rotation_ends_every_agent(tmp_path):
    path = tmp_path / "tiny.png"
    write_png(path, _room())
    out = tmp_path / "res"
    names = ["msp", "mst", "msa", "a3", "random", "ttr", "frontier", "zigzag", "aco"]
    assert cli.main(["--maps", str(path), "--preset", "map1", "--agents", *names, "--seeds", "1", "--jobs", "0",
                     "--out", str(out)]) == 0
    rows = _rows(out)
    assert sorted(r["agent"] for r in rows) == sorted(names)
    for r in rows:
        assert r["error"] == "" and r["terminated"] == "True" and float(r["completeness"]) == 100.0
        # MARS agents: the rotation (and nothing after it) is the whole episode
        assert r["agent"] in ("zigzag", "aco", "frontier") or r["decisions"] == "0"
    how_sure = (out / "summary.md").read_text().split("## How sure")[1]
    assert "| files | ttr | 1 | 1 | 1.000 | n/a (one seed) |" in how_sure


def test_a_map_no_robot_fits_and_an_unwritable_out_fail_before_any_run(tmp_path, capsys):
    small = tmp_path / "small.png"
    write_png(small, _room(20, 20))
    assert cli.main(["--maps", str(small), "--preset", "map1", "--agents", "msp", "--out", str(tmp_path / "a")]) == 2
    assert "no free cell has clearance" in capsys.readouterr().err and not (tmp_path / "a").exists()
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert cli.main(["--maps", "map1", "--agents", "msp", "--out", str(blocker / "res")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "is a file, not a folder" in err


class _Crashes(Agent):
    name = "crashes"

    def act(self, env, obs, info):
        raise RuntimeError("boom")


def test_a_run_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(agents._REGISTRY, "crashes", lambda **kw: _Crashes(**kw))
    path = tmp_path / "office.png"
    write_png(path, generate("office", 90, 120, 6, "map3"))
    out = tmp_path / "res"
    args = ["--maps", str(path), "--preset", "map3", "--agents", "crashes", "msp", "--seeds", "2", "--jobs", "0",
            "--out", str(out)]
    assert cli.main(args) == cli.EXIT_FAILED_RUNS
    err = capsys.readouterr().err
    assert "2 run(s) failed" in err and "RuntimeError: boom" in err
    rows = {(r["agent"], r["seed"]): r for r in _rows(out)}
    assert len(rows) == 4 and rows[("msp", "1")]["error"] == "" and int(rows[("msp", "1")]["poses"]) > 0
    assert rows[("crashes", "0")]["error"].startswith("RuntimeError: boom") and rows[("crashes", "0")]["poses"] == ""
    assert "crashes" not in (out / "summary.md").read_text()  # no results to report
    # a rerun retries the failed runs only, and keeps one row per run
    monkeypatch.setitem(agents._REGISTRY, "crashes", lambda **kw: agents.make("msp", **kw))
    assert cli.main(args) == 0
    assert "2 already in" in capsys.readouterr().out
    assert len(_rows(out)) == 4 and all(r["error"] == "" for r in _rows(out))


def _children(pid: int) -> list[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in found]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in state  # a zombie has ended


def _start_long_sweep(tmp_path) -> tuple[subprocess.Popen, list[int]]:
    proc = subprocess.Popen(EVAL + ["--maps", "map3", "--agents", "msp", "--seeds", "2", "--jobs", "2", "--out",
                                    str(tmp_path / "res")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a shell without job control starts its background jobs (as CI may
                            # start this test) with SIGINT ignored; the sweep is to get it
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    workers: list[int] = []
    for _ in range(120):  # the pool's workers (not its resource tracker) run the two seeds
        time.sleep(0.5)
        workers = [p for p in _children(proc.pid) if "multiprocessing.spawn" in Path(f"/proc/{p}/cmdline")
                   .read_bytes().decode(errors="replace")]
        if len(workers) == 2:
            break
    assert len(workers) == 2, "the sweep's workers did not start"
    time.sleep(3)  # mid-run
    return proc, workers


@pytest.mark.slow  # whole sweeps in subprocesses
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_stops_cleanly_and_says_how_to_resume(tmp_path):
    proc, workers = _start_long_sweep(tmp_path)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == cli.EXIT_INTERRUPTED and "Traceback" not in err
    if (tmp_path / "res" / "runs.csv").is_file():
        assert "run the same command again to resume" in err
    else:  # stopped before any run finished: it says so, and claims no saved runs
        assert "interrupted before any run finished: nothing was saved" in err and "runs are saved" not in err
    time.sleep(1)
    assert not any(_alive(p) for p in workers)


@pytest.mark.slow  # whole sweeps in subprocesses
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killing_the_sweep_leaves_no_worker_behind(tmp_path):
    proc, workers = _start_long_sweep(tmp_path)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    deadline = time.time() + 10
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers)


@pytest.mark.slow  # whole sweeps in subprocesses
def test_ray_gives_the_pool_s_poses(tmp_path):
    pytest.importorskip("ray")
    path = tmp_path / "office.png"
    write_png(path, generate("office", 90, 120, 7, "map3"))
    args = ["--maps", str(path), "--preset", "map3", "--agents", "msp", "frontier", "--seeds", "2", "--jobs", "2"]
    pool = subprocess.run(EVAL + args + ["--out", str(tmp_path / "pool")], capture_output=True, text=True,
                          timeout=600)
    ray = subprocess.run(EVAL + args + ["--backend", "ray", "--out", str(tmp_path / "ray")], capture_output=True,
                         text=True, timeout=600)
    assert pool.returncode == 0, pool.stderr[-2000:]
    assert ray.returncode == 0, ray.stderr[-2000:]
    key = lambda r: (r["map_digest"], r["agent"], r["seed"], r["poses"], r["completeness"])  # noqa: E731
    assert [key(r) for r in _rows(tmp_path / "ray")] == [key(r) for r in _rows(tmp_path / "pool")]
    assert len(_rows(tmp_path / "ray")) == 4
    assert (tmp_path / "ray" / "maps" / "office_msp.png").stat().st_size > 0
    again = subprocess.run(EVAL + args + ["--backend", "ray", "--out", str(tmp_path / "ray")], capture_output=True,
                           text=True, timeout=600)
    assert again.returncode == 0 and "4 already in" in again.stdout and "0 to do" in again.stdout


def test_the_interval_resamples_maps_then_seeds():
    rng = np.random.default_rng(0)
    pairs = [Paired(f"m{i}", tuple(range(4)), base * r, base) for i, r in enumerate((0.6, 0.8, 1.0, 1.3))
             for base in [rng.uniform(1000, 2000, 4)]]
    r = ratio_summary(pairs, n_resamples=2000)
    assert r.geomean == pytest.approx(float(np.exp(np.mean(np.log([0.6, 0.8, 1.0, 1.3])))))
    lo, hi = r.ci95
    assert lo < r.geomean < hi and lo > 0.6 and hi < 1.3
    assert r.worst == pytest.approx(1.3) and r.worst_map == "m3" and r.win_rate == pytest.approx(0.5 + 0.5 / 4)
    # noise between the seeds of a map widens the interval
    noisy = [Paired(p.map, p.seeds, p.agent * np.array([0.7, 1.3, 0.7, 1.3]), p.reference) for p in pairs]
    lo2, hi2 = ratio_summary(noisy, n_resamples=2000).ci95
    assert hi2 - lo2 > hi - lo
    one_seed = [Paired(p.map, (0,), p.agent[:1], p.reference[:1]) for p in pairs]
    assert ratio_summary(one_seed).ci95 is None


def test_a_new_model_of_an_agent_is_run_again_and_replaces_the_old_runs(tmp_path, monkeypatch, capsys):
    version = {"model_sha1": "aaaa"}

    def versioned(**kw):
        agent = agents.make("msp", **kw)
        agent.identity = dict(version)
        return agent

    monkeypatch.setitem(agents._REGISTRY, "learned", versioned)
    path = tmp_path / "office.png"
    write_png(path, generate("office", 90, 120, 6, "map3"))
    out = tmp_path / "res"
    args = ["--maps", str(path), "--preset", "map3", "--agents", "learned", "--seeds", "1", "--jobs", "0",
            "--out", str(out)]
    assert cli.main(args) == 0 and _rows(out)[0]["agent_params"] == '{"model_sha1": "aaaa"}'
    assert cli.main(args) == 0 and "1 already in" in capsys.readouterr().out
    version["model_sha1"] = "bbbb"
    assert cli.main(args) == 0
    printed = capsys.readouterr().out
    assert "made by another version of an agent" in printed and "0 already in" in printed
    assert [r["agent_params"] for r in _rows(out)] == ['{"model_sha1": "bbbb"}']


def test_the_sweep_gives_marker_settings_to_agents_by_their_action_type_not_their_name(monkeypatch):
    # an agent added with agents.register() that picks markers gets the completion check, planner
    # and decision variants as the built-in MARS rules do; a goal-driven one gets none of them
    from agents.mars import MarsAgent

    monkeypatch.setitem(agents._REGISTRY, "my-rule", lambda **kw: MarsAgent("proximity", **kw))
    args = cli.build_parser().parse_args(["--maps", "map1", "--agents", "my-rule", "frontier", "--seeds", "1",
                                          "--completion-check", "--planner", "a5", "astar"])
    tasks, _, labels = cli.build_tasks(args)
    assert labels == ["my-rule", "my-rule+cc", "my-rule@astar", "my-rule+cc@astar", "frontier"]
    by_label = {t.agent: t for t in tasks}
    assert by_label["my-rule+cc@astar"].env == {"completion_check": True, "decision": "target", "planner": "astar",
                                                "prune_unreachable": False}
    assert by_label["frontier"].env == {"prune_unreachable": False}
    with pytest.raises(dataclasses.FrozenInstanceError):
        by_label["frontier"].seed = 3


def test_the_retry_rule_is_a_setting_of_its_own_in_the_key_and_the_row():
    def tasks(*extra):
        args = cli.build_parser().parse_args(["--maps", "map1", "--agents", "msp", "--seeds", "1", *extra])
        return cli.build_tasks(args)[0]

    paper, retry = tasks("--movers", "office")[0], tasks("--movers", "office", "--retry-blocked")[0]
    assert paper.row()["movers"] == "office" and retry.row()["movers"] == "office(retry_blocked=True)"
    assert paper.settings != retry.settings and paper.key() != retry.key()
    assert retry.movers_config().retry_blocked and not paper.movers_config().retry_blocked
    with pytest.raises(ValueError, match="--retry-blocked needs --movers"):
        tasks("--retry-blocked")


def test_follow_replan_reaches_every_run_and_keys_them_apart_leaving_today_s_keys_as_they_were():
    def tasks(*extra):
        return cli.build_tasks(cli.build_parser().parse_args(
            ["--maps", "map3", "--agents", "msp", "frontier", "--seeds", "1", *extra]))[0]

    before, after = tasks(), tasks("--follow-replan")
    assert all("follow_replan" not in t.env for t in before)
    assert [t.env["follow_replan"] for t in after] == [True, True]  # the goal agents' controller too
    assert before[0].settings == cli.settings_key("map3", {}, before[0].env["prune_unreachable"])
    assert {t.settings for t in after}.isdisjoint({t.settings for t in before})
