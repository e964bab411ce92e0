"""The ``frfid`` command-line interface (installed as the package ``frfid_cli``).

One module per command group; each parses options, calls the library and prints. No
numerics live here.
"""
