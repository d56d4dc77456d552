"""Versions recorded, a known break said in one line, and no process-wide side effects."""

import json
import os
import subprocess
import sys

import jax
import pytest

from cimppo_jax import compat

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _python(code, env=None, timeout=300):
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=timeout
    )


def test_import_changes_no_environment_variable():
    changed = (
        "print(json.dumps({k: [before.get(k), os.environ.get(k)] "
        "for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)}))"
    )
    code = (
        "import json, os; before = dict(os.environ); import cimppo_jax; "
        "from cimppo_jax import policy_cim, gae, PenaltyConfig; import cimppo_jax.brax.runner; "
        f"{changed}; import cimppo_jax.gym.runner; {changed}"
    )
    pygame = "PYGAME_HIDE_SUPPORT_PROMPT"
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", pygame)}
    out = _python(code, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    ours, with_gym = (json.loads(line) for line in out.stdout.strip().splitlines()[-2:])
    assert ours == {}
    # gymnasium's own import sets this one (gymnasium/__init__.py); nothing else may change
    assert with_gym == {pygame: [None, "hide"]}


def test_the_entry_point_switch_sets_the_flag_once_and_only_before_jax_starts():
    code = (
        "import os; from cimppo_jax import compat; a = compat.avoid_cpu_scheduler_stall(); "
        "b = compat.avoid_cpu_scheduler_stall(); print(a, b, os.environ.get('XLA_FLAGS'))"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = _python(code, env=env)
    affected = compat._affected()
    flag = f"--{compat.SCHEDULER_OPTION}=false" if affected else "None"
    assert out.stdout.split() == [str(affected), "False", flag], out.stderr[-2000:]
    # the user's setting wins; after jax has started a backend nothing is changed
    user = f"--{compat.SCHEDULER_OPTION}=true"
    out = _python(code, env=dict(env, XLA_FLAGS=user))
    assert out.stdout.split() == ["False", "False", user]
    late = "import jax, os; jax.numpy.ones(1); " + code.split("; ", 1)[1]
    assert _python(late, env=env).stdout.split() == ["False", "False", "None"]


def test_versions_names_every_package():
    v = compat.versions()
    assert set(v) == set(compat.PACKAGES)
    assert v["jax"] == jax.__version__
    assert v["brax"] and v["mujoco"] and v["gymnasium"]


@pytest.mark.parametrize(
    "text, expected",
    [("0.10.2", (0, 10, 2)), ("0.11.0rc1", (0, 11, 0)), ("1.2.dev3", (1, 2)), ("", ())],
)
def test_version_tuple(text, expected):
    assert compat.version_tuple(text) == expected


def test_scheduler_option_only_on_cpu_and_on_affected_jax(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    since, until = compat.SCHEDULER_STALL_RELEASES
    affected = since <= compat.version_tuple(jax.__version__) < until
    assert compat.scheduler_workaround_applies("gpu") is False
    assert compat.scheduler_workaround_applies("tpu") is False
    assert compat.scheduler_workaround_applies("cpu") is affected
    assert compat.training_compiler_options("gpu") is None
    monkeypatch.setattr(jax, "__version__", "0.9.2")
    assert compat.scheduler_workaround_applies("cpu") is False
    monkeypatch.setattr(jax, "__version__", "0.11.0")  # not seen; XLA may not know the flag
    assert compat.scheduler_workaround_applies("cpu") is False
    monkeypatch.setattr(jax, "__version__", "0.10.0")
    assert compat.training_compiler_options("cpu") == {compat.SCHEDULER_OPTION: False}
    # a user's own XLA_FLAGS setting of the option wins
    monkeypatch.setenv("XLA_FLAGS", f"--{compat.SCHEDULER_OPTION}=true")
    assert compat.scheduler_workaround_applies("cpu") is False


def test_training_jit_is_jit_with_the_option():
    f = compat.training_jit(lambda x: x * 2.0)
    assert float(f(3.0)) == 6.0
    lowered = f.lower(1.0)  # the option reaches the compiler: an unknown one is refused
    lowered.compile()
    bad = jax.jit(lambda x: x, compiler_options={"xla_no_such_option_here": False})
    with pytest.raises(Exception, match="xla_no_such_option_here"):
        bad.lower(1.0).compile()


def test_known_break_is_one_line_before_anything_runs(monkeypatch, tmp_path):
    """mujoco without MjModel.geom_solmix beside a brax that reads it: one line, the fix."""
    import mujoco

    from cimppo_jax.brax.trainer import TrainConfig

    if not hasattr(mujoco.MjModel, "geom_solmix"):
        pytest.skip("this install has the break itself (mujoco >= 4.1)")
    monkeypatch.delattr(mujoco.MjModel, "geom_solmix")
    with pytest.raises(compat.IncompatibleVersionsError) as e:
        TrainConfig(env="inverted_pendulum", backend="generalized")
    msg = str(e.value)
    assert "\n" not in msg and "mujoco" in msg and "--brax-backend mjx" in msg
    assert "constraints.txt" in msg
    TrainConfig(env="inverted_pendulum", backend="mjx")  # mjx does not read it

    from experiments import sweep

    out = tmp_path / "sweep"
    with pytest.raises(SystemExit):
        sweep.main(
            ["--env", "inverted_pendulum", "--brax-backend", "generalized", "--out", str(out)]
        )
    assert not out.exists()


@pytest.mark.upstream
def test_scheduler_stall_still_reproduces():
    """Run by CI on the newest versions (``-m upstream``): when this fails, the jax release
    it ran on no longer stalls with the scheduler on (or :data:`compat.SCHEDULER_STALL_RELEASES`
    does not cover it and the stall is back): update the range.

    The workaround's program must finish; the same program with the scheduler on must not
    finish within five times as long (and at least 120 s).
    """
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    calls = 200
    probe = [sys.executable, "-m", "experiments.scheduler_probe", "--calls", str(calls)]
    run = lambda mode, t: subprocess.run(  # noqa: E731
        [*probe, "--mode", mode], capture_output=True, text=True, env=env, timeout=t, cwd=ROOT
    )
    fixed = run("library", 900)
    assert fixed.returncode == 0, fixed.stderr[-2000:]
    seconds = float(fixed.stdout.split()[-1])
    limit = max(120.0, 5 * seconds)
    try:
        stalled = run("on", limit)
    except subprocess.TimeoutExpired:
        return  # the stall: the workaround is still needed
    took = float(stalled.stdout.split()[-1]) if stalled.returncode == 0 else None
    pytest.fail(
        f"jax {jax.__version__}: {calls} calls with the scheduler on took {took} s against "
        f"{seconds} s with it off: the stall did not reproduce"
    )


@pytest.mark.upstream
def test_vmapped_envpool_init_still_hangs(tmp_path):
    """Run by CI on the newest versions (``-m upstream``): when this fails, the seed-vmapped
    envpool init (BipedalWalker-v3, 5 seeds, the scheduler off) no longer deadlocks in
    jaxlib's batched QR, and the runners' inits may vmap their rows again instead of
    mapping them one after another (``cimppo_jax.ppo.rows.map_rows``). On jax 0.10.2 it
    hung in 12 of 12 tries (docs/RELIABILITY.md, "What hangs XLA's CPU runtime").
    """
    pytest.importorskip("envpool")
    out = tmp_path / "probe"
    cmd = [sys.executable, "-m", "experiments.hang_probe", "--program", "envpool-init"]
    cmd += ["--arms", "default", "--tries", "2", "--timeout", "120", "--max-stacks", "0"]
    done = subprocess.run(
        [*cmd, "--out", str(out)], capture_output=True, text=True, timeout=600, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr[-2000:]
    counts = json.loads((out / "hangs.json").read_text())["counts"]["default"]
    assert counts["fail"] == 0, done.stdout[-2000:]
    assert counts["hang"] >= 1, f"jax {jax.__version__}: 2 of 2 vmapped inits finished"
