"""`legged-cmorl bench qp --json` end to end on a small actor: it runs, prints JSON, defaults to the quadruped's
observation and action sizes, and its primal scipy solve agrees with the dual once CG has converged (so the
benchmark compares two solutions of the same problem)."""

from __future__ import annotations

import json

import torch

from legged_cmorl.cli import main
from legged_cmorl.envs import make


def test_bench_qp_json_small(capsys):
    before = torch.get_num_threads()
    try:
        code = main(["bench", "qp", "--json", "--hidden", "4", "--states", "64", "--repeats", "1",
                     "--cg-iters", "150", "--threads", "1"])
    finally:
        torch.set_num_threads(before)
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["setting"]["N"] == 2 and out["setting"]["M"] == 3
    quadruped = make("quadruped", num_envs=1)  # the default shapes are the quadruped's
    assert (out["setting"]["obs_dim"], out["setting"]["action_dim"]) == (quadruped.obs_dim, quadruped.action_dim)
    for case, mode in (("normal", "normal"), ("recovery", "recovery")):
        row = out[case]
        assert row["mode"] == mode and row["qp_status"] == "PIQP_SOLVED"
        assert row["cg_residual_max"] < 1e-6
        assert row["step_rel_diff_primal_vs_dual"] < 1e-3
        # separately timed medians: on a loaded machine their order is not guaranteed, only that each was measured
        assert all(0 < row[key] < 60 for key in ("qp_piqp_s", "plan_s", "aggregate_s"))
