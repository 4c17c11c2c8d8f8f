"""Applications built on legged_cmorl (viser explorer, deployment runner), installed as the package
`legged_cmorl_apps`. Nothing in legged_cmorl imports them: their commands reach `legged-cmorl` through the entry
points that `commands.py` answers, and their imports of one another are relative, so the same files work from a
checkout (`apps.explorer...`) and installed."""
