"""The paper's comparison (Tables 4-6, Figures 6-7) and the paired statistics behind it:
``cli`` is ``eval/eval.py`` and ``mars-gym-eval``; ``sweep`` the maps, agents and runs; ``backends``
where runs execute; ``report`` runs.csv, summary.md and figure7.png; ``stats`` the paired ratios;
``compare`` any two agents of a runs.csv; ``decision_cost`` what an agent's decision costs."""
