"""The experiment layer: the closed loop, baselines, Table 1 and Figures 5-6, MLflow tracking.

Joins :mod:`growsnn_torch` (the network) and :mod:`sim` (the world); owns tracking. Scripts:
``python reproduce/table1.py``, ``reproduce/fig5.py``, ``reproduce/fig6.py``; see
docs/reproduce.md.
"""
