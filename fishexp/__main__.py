"""``python -m fishexp``: the command line."""

from fishexp.cli import main

main()
