"""The compendium: the notebook manifest, the runner, the static report and the CLI.

The runner is ``vsibf.compendium.reproduce.reproduce`` (``python -m vsibf reproduce``).
Imports the models and figures; nothing imports it.
"""

from .manifest import MANIFEST, REPO_ROOT, NotebookEntry
from .report import ReportError, build_report
from .reproduce import ReproduceError, RunInterrupted, RunnerInputError

__all__ = [
    "MANIFEST",
    "REPO_ROOT",
    "NotebookEntry",
    "ReportError",
    "ReproduceError",
    "RunInterrupted",
    "RunnerInputError",
    "build_report",
]
