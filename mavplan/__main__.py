"""``python -m mavplan`` runs the command line."""

from mavplan.cli import main

main()
