"""Checkpoints are data, never code: a crafted pickle runs nothing on any load path, and our own
checkpoints load weights-only with the same result as rsl_rl's (unsafe) ``runner.load``."""

from __future__ import annotations

import builtins
import pickle

import pytest
import torch

from hwbc.cli import main
from rl_residual import PolicyLoadError, TrainCfg, load_policy, stand_factory
from rl_residual.training import export_checkpoint, load_checkpoint_dict, load_into_runner, make_runner, train
from rl_residual.vec_env import ResidualVecEnv

TINY = TrainCfg(num_steps_per_env=8, num_mini_batches=2, num_learning_epochs=2, hidden_dims=(32, 32))


class _WritesMarker:
    """Unpickling this calls ``open(marker, "w")``: a file appears if the pickle is ever executed."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (builtins.open, (self.marker, "w"))


@pytest.fixture(params=["torch_zip", "legacy_pickle"])
def crafted(request, tmp_path):
    """(checkpoint path, marker path): an rsl_rl-shaped checkpoint whose unpickling writes the marker."""
    marker = tmp_path / "MARKER"
    payload = {"actor_state_dict": _WritesMarker(str(marker)), "iter": 3, "infos": None}
    path = tmp_path / "run" / "model_3.pt"
    path.parent.mkdir()
    if request.param == "torch_zip":
        torch.save(payload, path)
    else:
        path.write_bytes(pickle.dumps(payload))
    # Sanity check of the fixture itself: a full unpickle does run it.
    pickle.loads(pickle.dumps(_WritesMarker(str(tmp_path / "SELFTEST"))))
    assert (tmp_path / "SELFTEST").exists()
    return path, marker


def test_library_load_paths_run_nothing(crafted, go2, tmp_path):
    path, marker = crafted
    with pytest.raises(PolicyLoadError, match="could run code"):
        load_checkpoint_dict(path)
    with pytest.raises(PolicyLoadError, match="could run code"):
        load_policy(path)
    with pytest.raises(PolicyLoadError, match="could run code"):
        export_checkpoint(path, tmp_path / "exported")
    with pytest.raises(PolicyLoadError, match="could run code"):
        train(
            go2, "hybrid", 1, 2, 0, tmp_path / "resumed", resume=path, train_cfg=TINY, classical_factory=stand_factory
        )
    assert not marker.exists()
    assert not (tmp_path / "resumed").exists() and not (tmp_path / "exported").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "go2", "--controller", "hybrid", "--duration", "0.1", "--policy", "{ckpt}"],
        ["compare", "go2", "--controllers", "hybrid", "--policy", "{ckpt}", "--out", "{tmp}/cmp", "--seeds", "1"],
        ["export", "{ckpt}", "--out", "{tmp}/exp"],
        ["train", "go2", "--resume", "{ckpt}", "--out", "{tmp}/train", "--iterations", "1", "--workers", "0"],
    ],
    ids=["run", "compare", "export", "train"],
)
def test_cli_refuses_a_crafted_checkpoint(crafted, tmp_path, capsys, argv):
    path, marker = crafted
    argv = [a.format(ckpt=path, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "could run code" in err and "Traceback" not in err
    assert not marker.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["SELFTEST", "run"]  # nothing written


def test_weights_only_resume_equals_rsl_rl_load(go2, tmp_path):
    """Our weights-only load into a runner gives the same networks, optimiser and iteration as rsl_rl's
    ``runner.load`` of the same (trusted) checkpoint."""
    env = ResidualVecEnv(go2, 2, "hybrid", classical_factory=stand_factory)
    try:
        torch.manual_seed(0)
        source = make_runner(env, TINY, log_dir=None)
        with torch.no_grad():
            for p in source.alg.get_policy().parameters():
                p.add_(torch.randn_like(p))
        source.current_learning_iteration = 7
        ckpt_path = tmp_path / "model_7.pt"
        source.save(str(ckpt_path))

        torch.manual_seed(1)
        ours = make_runner(env, TINY, log_dir=None)
        load_into_runner(ours, load_checkpoint_dict(ckpt_path))
        torch.manual_seed(2)
        theirs = make_runner(env, TINY, log_dir=None)
        theirs.load(str(ckpt_path))  # weights_only=False: acceptable here, we wrote the file
    finally:
        env.close()
    assert ours.current_learning_iteration == theirs.current_learning_iteration == 7
    for a, b, c in zip(
        ours.alg.get_policy().state_dict().values(),
        theirs.alg.get_policy().state_dict().values(),
        source.alg.get_policy().state_dict().values(),
        strict=True,
    ):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
        torch.testing.assert_close(a, c, rtol=0, atol=0)
    assert ours.alg.optimizer.state_dict()["param_groups"] == theirs.alg.optimizer.state_dict()["param_groups"]


def test_train_never_mixes_runs(go2, tmp_path):
    """A non-empty run folder is refused; with ``overwrite`` it is replaced as a whole, and the checkpoint
    reported is the one this run wrote (not an earlier run's model_<larger it>.pt)."""
    from robots.io import OutputError

    out = tmp_path / "run"
    out.mkdir()
    (out / "model_99.pt").write_bytes(b"an earlier run's checkpoint")
    kw = dict(train_cfg=TINY, classical_factory=stand_factory)
    with pytest.raises(OutputError, match="not empty"):
        train(go2, "hybrid", 1, 2, 0, out, **kw)
    assert sorted(p.name for p in out.iterdir()) == ["model_99.pt"]
    result = train(go2, "hybrid", 1, 2, 0, out, overwrite=True, **kw)
    assert result.checkpoint == out / "model_0.pt" and result.iterations == 0
    assert sorted(p.name for p in out.glob("model_*.pt")) == ["model_0.pt"]
    assert load_checkpoint_dict(result.checkpoint)["iter"] == 0
    assert result.onnx.is_file() and load_policy(result.onnx).meta.mode == "hybrid"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no staging folder left
