"""Where the Hydra configs live: the repository's ``conf/`` (the package is installed with
``pip install -e .`` from a clone).

Entry points pass this absolute path to ``@hydra.main``: a relative ``config_path`` is
resolved against the package when the program is started as a console script.
"""

from pathlib import Path

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
"""Absolute path of the repository's ``conf/`` folder."""
