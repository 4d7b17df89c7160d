"""What every tutorial lesson (``studies/tutorials/``) shares: headless drawing when run as
a script, the output folder and saving a figure (``from ems.report.lesson import plt, saver``;
importing this module picks matplotlib's backend, so only the lessons import it).

Run as a script (``python studies/tutorials/02_dynamic_programming.py``) the figures go only
into files (matplotlib's Agg backend); under a Jupyter kernel they are also shown inline.
Each lesson writes its PNG files into ``$EMS_TUTORIAL_OUT`` or ``out/tutorials/<lesson>``.
"""
import os
import sys
from pathlib import Path

import matplotlib

if "ipykernel" not in sys.modules:  # a script: draw into files only
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def saver(lesson: str):
    """``save(fig, name)`` for the lesson ``lesson``: writes ``fig`` as ``<out>/name.png``
    (``<out>`` = ``$EMS_TUTORIAL_OUT`` or ``out/tutorials/<lesson>``, created), shows it in a
    notebook, then closes it."""
    out = Path(os.environ.get("EMS_TUTORIAL_OUT", f"out/tutorials/{lesson}"))
    out.mkdir(parents=True, exist_ok=True)

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / f"{name}.png", dpi=100)
        if "ipykernel" in sys.modules:
            plt.show()
        plt.close(fig)

    return save
