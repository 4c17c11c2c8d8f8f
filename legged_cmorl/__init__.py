"""legged-cmorl: constrained multi-objective RL (CoMOGA) for legged robots in MuJoCo."""

__version__ = "0.1.0"
