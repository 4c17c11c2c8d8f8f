"""Applications built on legged_cmorl (viser explorer, deployment runner)."""
