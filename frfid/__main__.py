"""``python -m frfid`` runs the command-line interface."""

from frfid_cli.app import main

if __name__ == "__main__":
    main()
