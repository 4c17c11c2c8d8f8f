"""Every accepted setting leaves a run that works: numbers are finite and in range before anything is written.

The properties (hypothesis, derandomized) drive the `--set` grammar with arbitrary keys and values: an item is
either refused with a ConfigError naming its key, or it gives a config that passes validation and round-trips
through config.json.
"""

from __future__ import annotations

import json
from dataclasses import fields

import pytest
from hypothesis import given
from hypothesis import strategies as st

from legged_cmorl.cli import main
from legged_cmorl.runner.config import ConfigError, PpoLagConfig, TrainConfig, apply_overrides, load_config_file
from legged_cmorl.runner.config import apply_overrides as apply_ppo


def _numeric_keys(config) -> list[str]:
    return [f"{section.name}.{f.name}" for section in fields(config) for f in fields(getattr(config, section.name))
            if f.type in ("int", "float", int, float)]


@pytest.mark.parametrize("config, apply", [(TrainConfig, apply_overrides), (PpoLagConfig, apply_ppo)])
def test_every_numeric_setting_refuses_nan_inf_and_negative_values(config, apply):
    keys = _numeric_keys(config())
    assert "comoga.max_grad_norm" in keys or "ppo_lag.max_grad_norm" in keys
    for key in keys:
        for value in ("nan", "inf", "-inf", "-1"):
            with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
                apply(config(), [f"{key}={value}"])


@pytest.mark.parametrize("item, message", [
    ("comoga.max_grad_norm=0", "comoga.max_grad_norm: expected a number > 0"),
    ("network.actor_hidden=[0]", "network.actor_hidden: expected a list of layer widths >= 1"),
    ("network.actor_hidden=[-5, 3]", "network.actor_hidden: expected a list of layer widths >= 1"),
    ("network.critic_hidden=[64, 0]", "network.critic_hidden: expected a list of layer widths >= 1"),
    ("network.activation=gelu", "network.activation: expected one of"),
    ("run.seed=18446744073709551616", r"run.seed: expected an integer in \[0, 4294967295\]"),
    ("comoga.fixed_preferences=[[NaN, 1]]", r"comoga.fixed_preferences\[0\]\[0\]: expected a finite number"),
    ("run.env_overrides.push_vel=Infinity", "run.env_overrides.push_vel: expected a finite number"),
])
def test_settings_that_used_to_break_a_run_are_refused(item, message):
    with pytest.raises(ConfigError, match=message):
        apply_overrides(TrainConfig(), [item])


def test_the_defaults_and_the_shipped_configs_pass():
    from legged_cmorl.policy import SHIPPED_POLICIES_DIR

    apply_overrides(TrainConfig(), [])
    apply_ppo(PpoLagConfig(), [])
    for path in sorted(SHIPPED_POLICIES_DIR.glob("*/config.json")):
        load_config_file(path)


def test_a_refused_setting_with_force_leaves_the_old_run_untouched(tmp_path, capsys):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    files = {"config.json": b"{}", "metrics.jsonl": b"{}\n", "checkpoints/latest.pt": b"old",
             "checkpoints/iter_000050.pt": b"old"}
    for name, data in files.items():
        (run / name).write_bytes(data)
    for item in ("comoga.max_kl=inf", "comoga.max_grad_norm=nan", "network.actor_hidden=[0]"):
        assert main(["train", "--run-dir", str(run), "--force", "--set", item, "--no-progress"]) == 2
        assert item.split("=")[0] in capsys.readouterr().err
        assert {str(p.relative_to(run)): p.read_bytes() for p in run.rglob("*") if p.is_file()} == files


@pytest.mark.parametrize("argv", [["train", "--seed", "-1"], ["train", "--seed", str(2**64)],
                                  ["eval", ".", "--seed", "-1"], ["explore", "--seed", "-1"],
                                  ["train", "--num-envs", "0"], ["explore", "--port", "99999"]])
def test_a_bad_flag_value_names_the_flag(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    flag = next(word for word in argv if word.startswith("--"))
    assert f"argument {flag}: expected an integer " in capsys.readouterr().err


# ---------------------------------------------------------------- properties of the --set grammar
_FLOATS = st.one_of(st.sampled_from(["inf", "nan", "-inf", "Infinity", "1e400"]), st.floats().map(repr),
                    st.sampled_from([0.0, -0.0, 1.0, 0.5, 1e-300, 1e300, -1.0, 1.5, 0.99, 1e-3]).map(repr))
_INTS = st.one_of(st.integers(min_value=-5, max_value=600), st.sampled_from([2**32 - 1, 2**32, 2**64, -(2**63)]),
                  st.just("1" + "0" * 400)).map(str)
_STRS = st.one_of(st.sampled_from(["quadruped", "biped", "comoga", "ls", "lag", "cagrad-lag", "ppo-lag", "hybrid",
                                   "dirichlet", "mean_step", "old", "elu", "tanh", "gelu", "separate", "shared", ""]),
                  st.text(max_size=6))
_BY_TYPE = {
    "float": _FLOATS, "int": _INTS, "str": _STRS,
    "bool": st.sampled_from(["true", "false", "yes", "off", "1", "2", "maybe", "nan"]),
    "list[int]": st.lists(st.integers(min_value=-6, max_value=300), max_size=3).map(json.dumps),
    "list[list[float]]": st.lists(st.lists(st.floats(min_value=-0.5, max_value=1.5) | st.just(float("nan")),
                                           min_size=1, max_size=3), max_size=2).map(lambda v: json.dumps(v)),
    "dict": st.dictionaries(st.sampled_from(["push_vel", "randomize", "nope"]),
                            st.one_of(st.floats(allow_nan=True), st.booleans()), max_size=2).map(json.dumps),
    "dict[str, float]": st.dictionaries(st.sampled_from(["foot_contact", "balance", "nope"]),
                                        st.one_of(st.floats(allow_nan=True), st.booleans()), max_size=2
                                        ).map(json.dumps),
}
_KEY_TYPES = {f"{section.name}.{f.name}": str(f.type) for section in fields(TrainConfig())
              for f in fields(getattr(TrainConfig(), section.name))}


def test_every_setting_type_has_a_strategy():
    """A setting of a new type brings its strategy, so the property below can draw every key."""
    assert set(_KEY_TYPES.values()) <= set(_BY_TYPE)


_ITEM = st.one_of(
    st.sampled_from(sorted(_KEY_TYPES)).flatmap(lambda key: _BY_TYPE[_KEY_TYPES[key]].map(lambda v: f"{key}={v}")),
    st.tuples(st.sampled_from(["comoga", "nonsense", "comoga.max_kl.x", "max_kl", "run.env_overrides.push_vel",
                               " comoga.gamma", "run.seed "]), _FLOATS | _STRS).map("=".join),
    st.text(max_size=12),
)


@given(items=st.lists(_ITEM, min_size=1, max_size=3))
def test_set_items_are_refused_with_a_config_error_or_give_a_valid_config(items):
    try:
        config = apply_overrides(TrainConfig(), items)
    except ConfigError:
        return
    # accepted: every number finite, and it validates again unchanged after a trip through config.json
    again = TrainConfig.from_dict(json.loads(json.dumps(config.to_dict(), allow_nan=False)))
    assert again.to_dict() == config.to_dict()


@given(data=st.dictionaries(st.sampled_from(["run", "comoga", "network", "extra"]),
                            st.dictionaries(st.sampled_from(["seed", "max_kl", "gamma", "actor_hidden", "num_groups",
                                                             "activation", "nope"]),
                                            st.one_of(st.none(), st.booleans(), st.floats(),
                                                      st.integers() | st.just(10**400),
                                                      st.text(max_size=4), st.lists(st.integers(), max_size=2))),
                            max_size=3))
def test_config_json_is_refused_with_a_config_error_or_loads_a_valid_config(data):
    try:
        config = TrainConfig.from_dict(data)
    except ConfigError:
        return
    apply_overrides(config, [])  # passes validation as it stands


def test_a_removed_setting_reads_only_at_the_value_the_code_behaves_as(tmp_path):
    """A config.json written while `comoga.protect_unpreferred` existed still loads at its one surviving value, as
    today's config; the other value is refused by name (the run trained a behaviour this version does not have)."""
    data = TrainConfig().to_dict()
    path = tmp_path / "config.json"
    for key, kept, gone in (("protect_unpreferred", True, False), ("distill_fresh_optimizer", False, True)):
        path.write_text(json.dumps({**data, "comoga": {**data["comoga"], key: kept}}))
        assert load_config_file(path).to_dict() == data
        path.write_text(json.dumps({**data, "comoga": {**data["comoga"], key: gone}}))
        with pytest.raises(ConfigError, match=f"comoga.{key}={json.dumps(gone)}: this setting was removed"):
            load_config_file(path)
