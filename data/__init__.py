"""Built-in robot descriptions (``robots/*.toml``) and scenarios (``scenarios/*.toml``).

Installed as the resource package ``frfid_data``; see :mod:`frfid.robots`.
"""
