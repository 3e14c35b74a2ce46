"""``python -m salctl``: the same as the ``salctl`` command (workers start this way)."""

from salctl.cli import main

main()
