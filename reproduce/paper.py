"""The paper's published numbers, as constants.

Source: A. Huemer, D. Elizondo, M. Gongora, "A Constructive Neural Network for Evolving a
Machine Controller in Real-Time", Sect. 6.2, Table 1 ("Results of 50 simulation runs"; each
run stopped after 20000 control cycles; speeds "in internal units of the simulation").
"""

from __future__ import annotations

SOURCE = (
    "Huemer, Elizondo & Gongora, 'A Constructive Neural Network for Evolving a Machine "
    "Controller in Real-Time', Sect. 6.2, Table 1 (50 simulation runs x 20000 cycles)"
)

#: Table 1 of the paper: row → (min, max, avg), rows in the paper's order.
TABLE1: dict[str, tuple[float, float, float]] = {
    "total_reward": (664.82, 7486.24, 4014.02),
    "average_reward": (0.03, 0.37, 0.20),
    "max_speed": (657.00, 1056.00, 1015.92),
    "average_speed": (102.74, 971.63, 260.37),
    "crashes": (0.00, 13.00, 4.50),
    "neurons": (16.00, 38.00, 22.46),
    "excitatory_axons": (14.00, 178.00, 45.28),
    "excitatory_dendrites": (4.00, 139.00, 27.88),
    "inhibitory_axons": (4.00, 7.00, 4.36),
}

#: Row labels as printed in the paper.
TABLE1_LABELS: dict[str, str] = {
    "total_reward": "Total reward",
    "average_reward": "Average reward",
    "max_speed": "Maximum speed",
    "average_speed": "Average speed",
    "crashes": "Crashes",
    "neurons": "Neurons",
    "excitatory_axons": "Excitatory axons",
    "excitatory_dendrites": "Excitatory dendrites",
    "inhibitory_axons": "Inhibitory axons",
}

#: The paper's protocol for Table 1.
TABLE1_RUNS = 50
TABLE1_CYCLES = 20000

__all__ = ["SOURCE", "TABLE1", "TABLE1_CYCLES", "TABLE1_LABELS", "TABLE1_RUNS"]
