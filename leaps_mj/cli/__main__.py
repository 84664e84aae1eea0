"""``python -m leaps_mj.cli``: the ``leaps-mj`` command (the scripts that remake the shipped
weights call it so)."""

from leaps_mj.cli import console

console()
