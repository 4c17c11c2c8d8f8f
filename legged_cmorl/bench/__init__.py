"""Benchmarks (`legged-cmorl bench NAME --json`): each prints one JSON object with its figures and baselines
measured in the same process, so ratios are comparable across machines. See `legged_cmorl.cli.BENCHMARKS`; the apps
add theirs (`bench explore`) through the `legged_cmorl.benchmarks` entry points."""
