"""`python -m legged_cmorl` is the same as the `legged-cmorl` command."""

from legged_cmorl.cli import main

raise SystemExit(main())
