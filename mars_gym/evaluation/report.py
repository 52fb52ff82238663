"""Report writers of eval.py: runs.csv, summary.md (Tables 4-6), the Figure 7 plot. All atomic."""

from __future__ import annotations

import contextlib
import csv
import io
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from mars_gym.files import write_atomic

from .stats import paired_poses, ratio_summary

COLUMNS = ["map", "map_digest", "map_set", "preset", "agent", "agent_params", "seed", "settings", "sensor", "pose",
           "movers", "planner", "prune", "follow_replan", "poses", "completeness", "completeness_reachable", "accuracy",
           "occupied_precision", "occupied_recall", "false_free", "pose_error_rms_px", "pose_error_max_px",
           "collisions", "false_markers", "lost", "ghost_cells", "ghost_share", "stale_ghost_cells",
           "stale_ghost_share", "ghost_cells_peak", "mover_collisions", "abandoned_by_movers", "movers_retried",
           "path_px", "markers_created",
           "markers_abandoned", "targets_capped", "markers_pruned", "poses_abandoned", "poses_pruned", "decisions",
           "pt_s", "nt_s", "tt_s", "terminated", "truncated", "error"]
#: the map's and the pose's quality against the truth (docs/realism.md), from ``Explorer.metrics``
QUALITY_COLUMNS = ("occupied_precision", "occupied_recall", "false_free", "pose_error_rms_px", "pose_error_max_px",
                   "collisions", "false_markers", "lost", "ghost_cells", "ghost_share", "stale_ghost_cells",
                   "stale_ghost_share", "ghost_cells_peak", "mover_collisions", "abandoned_by_movers", "movers_retried")

# design §11: the paper's figures (10 runs each), NP mean and std, and MC where below 100 %.
PAPER_NP = {
    "map1": {"zigzag": (13070, 102), "aco": (7743, 108), "mst": (11370, 1178), "msp": (10952, 437),
             "msa": (17537, 10541)},
    "map2": {"zigzag": (39964, 167), "aco": (18761, 146), "mst": (26983, 3886), "msp": (24343, 1300),
             "msa": (32106, 1130)},
    "map3": {"zigzag": (182458, 647), "aco": (148219, 1177), "mst": (54483, 1492), "msp": (52790, 645),
             "msa": (59285, 1184)},
}
PAPER_MC = {"map3": {"mst": (99.8, 0.5), "msp": (99.5, 1.4)}}
PAPER_PT = {"map1": {"aco": 1756.0}, "map2": {"aco": 11459.0}, "map3": {"aco": 118235.0}}


#: columns added since runs.csv files that are still read were written: a row of such a file reads
#: "" there (not recorded; its ``settings`` key still tells the runs apart) and is written back
#: with the column
LATER_COLUMNS = ("follow_replan",)


def read_runs(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    missing = set(COLUMNS) - set(rows[0]) if rows else set()
    if missing - set(LATER_COLUMNS):
        raise ValueError(f"{path}: not a runs.csv of this version of eval.py (missing columns "
                         f"{sorted(missing)}); give a new --out")
    for column in missing:
        for row in rows:
            row[column] = ""
    return rows


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock beside ``path`` (``.NAME.lock``) while the block runs: POSIX ``flock``,
    which the OS drops when a process dies; where there is no ``fcntl`` (Windows), no lock."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on the platforms we test
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with (path.parent / f".{path.name}.lock").open("a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def merge_runs(path: Path, rows: list[dict], dropped: list[dict], key, order) -> list[dict]:
    """Write ``rows`` to ``path`` with the rows that another sweep into the same folder wrote
    meanwhile, sorted by ``order`` (a sort key), and return them all. A row on disk whose
    ``key`` none of ``rows`` has, and that is not one of ``dropped`` (the rows this sweep read and
    chose to run again), is kept. Under a lock, so that two sweeps writing one runs.csv at once
    lose no row (each wrote what it had read at its start before: docs/ppo.md lost runs that way)."""
    ours = {key(r) for r in rows}
    gone = {tuple(sorted(r.items())) for r in dropped}
    with _locked(path):
        others = [r for r in read_runs(path) if key(r) not in ours and tuple(sorted(r.items())) not in gone]
        merged = sorted([*rows, *others], key=order)
        write_runs(path, merged)
    return merged


def write_runs(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    write_atomic(path, buf.getvalue())


def _groups(rows):
    out = defaultdict(list)
    for r in rows:
        out[(r["map"], r["agent"])].append(r)
    return out


def _stat(values) -> tuple[float, float]:
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std(ddof=0)) if a.size else (math.nan, math.nan)


def _fmt(mean, std, digits=0):
    return f"{mean:,.{digits}f} ± {std:,.{digits}f}"


def display_rows(rows: list[dict]) -> list[dict]:
    """The rows that finished (no error), with a map label that tells maps of one name apart: a
    label that names two contents (two files of one name, or a map edited between sweeps) gets
    the start of each one's digest."""
    ok = [{**r, "agent": robot_label(r)} for r in rows if not r.get("error")]
    digests = defaultdict(set)
    for r in ok:
        digests[r["map"]].add(r["map_digest"])
    return [{**r, "map": f"{r['map']} ({r['map_digest'][:6]})"} if len(digests[r["map"]]) > 1 else r for r in ok]


def robot_label(row: dict) -> str:
    """The agent's name, with the sensor and pose where they are not the paper's and the movers
    where the world is not static (``msp@lds01+matched``, ``msp@office``): the tables keep such
    runs apart, and pair them with the paper's robot's."""
    sensor, pose = row.get("sensor") or "ideal", row.get("pose") or "exact"
    movers = row.get("movers") or "static"
    parts = [] if sensor == "ideal" and pose == "exact" else [f"{sensor}+{pose}"]
    if movers != "static":
        parts.append(movers)
    return f"{row['agent']}@{'+'.join(parts)}" if parts else row["agent"]


def movers_markdown(rows: list[dict], maps: list[str], agents_order: list[str]) -> list[str]:
    """The movers' table (docs/movers.md), where a run had movers: ghost cells at the end (and as
    a share of the free space) and at their peak, collisions with movers, targets abandoned by
    movers and retried, means over the runs."""
    moving = [r for r in rows if (r.get("movers") or "static") != "static"]
    if not moving:
        return []
    groups = _groups(moving)
    lines = ["## Movers: what people walking through the map left behind", "",
             "Ghost cells: cells G calls occupied that are free in the static truth, at the end (and as % of the",
             "free space the robot starts in) and at their peak; stale: those no mover stands on at the end (left",
             "behind, not a person seen where they stand); collisions with movers; targets abandoned with a",
             "mover's ghost near their spot, and markers the retry rule gave back. Means over the runs.", "",
             "| map | agent | runs | ghost cells | ghost % | stale ghost % | ghost peak | mover collisions "
             "| abandoned by movers | retried |", "|---|---|---|---|---|---|---|---|---|---|"]
    for m in maps:
        for a in agents_order:
            g = groups.get((m, a))
            if not g:
                continue

            def mean(key, g=g):
                return _column_mean(g, key)
            lines.append(f"| {m} | {a} | {len(g)} | {mean('ghost_cells'):.0f} | {100 * mean('ghost_share'):.3f} | "
                         f"{100 * mean('stale_ghost_share'):.3f} | {mean('ghost_cells_peak'):.0f} | "
                         f"{mean('mover_collisions'):.1f} | "
                         f"{mean('abandoned_by_movers'):.1f} | {mean('movers_retried'):.1f} |")
    return lines + [""]


def _column_mean(g: list[dict], key: str) -> float:
    """The mean of a column over runs that have it (an older runs.csv may leave it empty)."""
    return float(np.mean([float(r[key]) for r in g if r.get(key) not in (None, "")] or [math.nan]))


def _quality_cells(g: list[dict]) -> str:
    """The accuracy columns of Table 4: occupied precision and recall, false free (%), pose error
    (RMS px), collisions and false markers (docs/realism.md)."""
    def mean(key):
        return _column_mean(g, key)
    return (f"{mean('occupied_precision'):.3f} | {mean('occupied_recall'):.3f} | {100 * mean('false_free'):.3f} | "
            f"{mean('pose_error_rms_px'):.2f} | {mean('collisions'):.1f} | {mean('false_markers'):.0f}")


def uncertainty_markdown(rows: list[dict], agents_order: list[str], reference: str) -> list[str]:
    """Per map set and agent: poses against ``reference``, paired, with a 95 % interval."""
    lines = [f"## How sure: poses against {reference}", "",
             f"Per map, the agent's mean poses over the start seeds both ran divided by {reference}'s;",
             "over maps, the geometric mean of these ratios, with a 95 % interval from a bootstrap that",
             "resamples the maps, then the seeds within each map (scipy.stats.bootstrap). Win rate: the",
             f"share of paired episodes with fewer poses than {reference}. Worst: the highest per-map ratio.", ""]
    if not any(r["agent"] == reference for r in rows):
        return lines + [f"No run of {reference!r} here: nothing to compare with (--reference NAME).", ""]
    lines += [f"| map set | agent | maps | paired episodes | NP / {reference} | 95 % CI | win rate | worst |",
              "|---|---|---|---|---|---|---|---|"]
    sets = list(dict.fromkeys(r["map_set"] for r in rows))
    one_seed = False
    for map_set in sets + (["all"] if len(sets) > 1 else []):
        sub = rows if map_set == "all" else [r for r in rows if r["map_set"] == map_set]
        for agent in agents_order:
            if agent == reference:
                continue
            pairs = paired_poses(sub, agent, reference)
            if not pairs:
                continue
            r = ratio_summary(pairs)
            one_seed |= r.ci95 is None
            ci = f"{r.ci95[0]:.3f}-{r.ci95[1]:.3f}" if r.ci95 else "n/a (one seed)"
            lines.append(f"| {map_set} | {agent} | {r.maps} | {r.episodes} | {r.geomean:.3f} | {ci} | "
                         f"{100 * r.win_rate:.0f} % | {r.worst:.2f} ({r.worst_map}) |")
    if one_seed:
        lines += ["", "n/a: with one seed per map the interval cannot be computed (no spread within a map "
                  "to resample); run more seeds (--seeds)."]
    return lines + [""]


def summary_markdown(rows: list[dict], agents_order: list[str], reference: str = "msp") -> str:
    rows = display_rows(rows)
    agents_order = list(dict.fromkeys([*agents_order, *(r["agent"] for r in rows)]))
    groups = _groups(rows)
    maps = list(dict.fromkeys(r["map"] for r in rows))
    agents_present = [a for a in agents_order if any((m, a) in groups for m in maps)]
    lines = ["# mars_gym evaluation", "",
             f"{len(rows)} runs. NP: poses to completion (initial rotation included); MC: completeness (%) of the",
             "observable free space (design §9). Paper: Ribeiro et al. 2025, Tables 4-5, on their own maps, which",
             "are not published; our maps follow Fig. 5's description, so compare orders and ratios, not values.",
             ""]
    lines += ["## Table 4: number of poses (NP) and mapping completeness (MC)", "",
              "Accuracy against the truth (docs/realism.md): occupied precision and recall (1 px tolerance),",
              "false free (% of G's free cells that are obstacles), pose error (RMS, px), collisions and false",
              "markers, means over the runs. An agent named `agent@sensor+pose` ran an imperfect robot.", "",
              "| map | agent | runs | NP | MC % | precision | recall | false free % | pose RMS px | collisions | "
              "false markers | abandoned (capped) | pruned | paper NP | paper MC % |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in maps:
        for a in agents_present:
            g = groups.get((m, a))
            if not g:
                continue
            np_ = _stat([float(r["poses"]) for r in g])
            mc = _stat([float(r["completeness"]) for r in g])
            ab = sum(int(float(r["markers_abandoned"])) for r in g)
            capped = sum(int(float(r["targets_capped"])) for r in g)
            pruned = sum(int(float(r["markers_pruned"])) for r in g)
            p_np = PAPER_NP.get(m, {}).get(a)
            p_mc = PAPER_MC.get(m, {}).get(a, (100.0, 0.0) if p_np else None)
            lines.append(f"| {m} | {a} | {len(g)} | {_fmt(*np_)} | {_fmt(*mc, 2)} | {_quality_cells(g)} | "
                         f"{ab} ({capped}) | {pruned} | "
                         f"{_fmt(*p_np) if p_np else '-'} | {_fmt(*p_mc, 1) if p_mc else '-'} |")
    lines += [""] + movers_markdown(rows, maps, agents_present)
    lines += ["## Table 5: preprocessing (PT), navigation (NT) and total (TT) time, seconds", "",
              "| map | agent | PT | NT | TT | paper PT |", "|---|---|---|---|---|---|"]
    for m in maps:
        for a in agents_present:
            g = groups.get((m, a))
            if not g:
                continue
            pt, nt, tt = (_stat([float(r[k]) for r in g]) for k in ("pt_s", "nt_s", "tt_s"))
            paper = PAPER_PT.get(m, {}).get(a)
            lines.append(f"| {m} | {a} | {_fmt(*pt, 2)} | {_fmt(*nt, 2)} | {_fmt(*tt, 2)} | "
                         f"{f'{paper:,.0f}' if paper else '-'} |")
    lines += ["", "## Table 6: variation of NP, (NP_row - NP_col) / NP_row x 100", "",
              "How many fewer poses (%) the column's method needs than the row's (design §9).", ""]
    for m in maps:
        present = [a for a in agents_present if (m, a) in groups]
        means = {a: _stat([float(r["poses"]) for r in groups[(m, a)]])[0] for a in present}
        lines += [f"### {m}", "", "| row \\ col | " + " | ".join(present) + " |",
                  "|---|" + "---|" * len(present)]
        for row in present:
            cells = [f"{(means[row] - means[c]) / means[row] * 100:+.1f}" if c != row else "-" for c in present]
            lines.append(f"| {row} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += uncertainty_markdown(rows, agents_order, reference)
    return "\n".join(lines) + "\n"


def figure7(rows: list[dict], agents_order: list[str], path: Path) -> Path | None:
    """Poses (a) and total time (b) per method per map, with error bars (one std)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    rows = display_rows(rows)
    groups = _groups(rows)
    maps = list(dict.fromkeys(r["map"] for r in rows))
    present = [a for a in agents_order if any((m, a) in groups for m in maps)]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    width = 0.8 / max(1, len(present))
    x = np.arange(len(maps))
    cmap = plt.get_cmap("tab10" if len(present) <= 10 else "tab20")  # one colour per agent
    for i, a in enumerate(present):
        for ax, key in zip(axes, ("poses", "tt_s")):
            stats = [_stat([float(r[key]) for r in groups[(m, a)]]) if (m, a) in groups else (np.nan, 0) for m in maps]
            ax.bar(x + i * width, [s[0] for s in stats], width, yerr=[s[1] for s in stats], label=a, capsize=2,
                   color=cmap(i % cmap.N))
    lows = {key: [float(r[key]) for r in rows if r.get(key) not in (None, "") and float(r[key]) > 0]
            for key in ("poses", "tt_s")}
    for ax, key, title in zip(axes, ("poses", "tt_s"), ("(a) number of poses", "(b) total simulation time (s)")):
        ax.set_xticks(x + width * (len(present) - 1) / 2)
        ax.set_xticklabels(maps)
        ax.set_yscale("log")
        if lows[key]:  # the axis starts a decade below the smallest bar, so bars compare by height
            ax.set_ylim(bottom=10.0 ** (np.floor(np.log10(min(lows[key]))) - 1))
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(ncol=3, fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return path
