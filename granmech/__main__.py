"""``python -m granmech ...``: the same command line as the ``granmech`` script."""
from granmech.cli import app

app(prog_name="granmech")
