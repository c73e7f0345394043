import pytest

from rig import trainer as trainer_module
from rig.config import make_config
from rig.pretrain_cache import PretrainCache, key
from rig.trainer import train
from studyrun import TIMING


def _epochs(result):
    """Every non-timing column of every epoch, and the eval positions."""
    return [(e.row() | {name: None for name in TIMING},
             e.positions.tolist()) for e in result.epochs]


def _count_pretrainings(monkeypatch) -> list:
    calls = []
    original = trainer_module._pretrain_vae
    monkeypatch.setattr(trainer_module, "_pretrain_vae", lambda *args: calls.append(1) or original(*args))
    return calls


@pytest.mark.parametrize("env", ["nowall", "push"])
def test_a_run_from_the_cache_equals_one_that_pretrained(env, tmp_path, monkeypatch):
    config = make_config("smoke", env=env, mode="autotune", epochs=2, seed=5, threads=1)
    pretrainings = _count_pretrainings(monkeypatch)
    plain = train(config)
    cache = PretrainCache(tmp_path)
    stored = train(config, pretrain_cache=cache)  # a miss: pretrains and stores
    found = train(config, pretrain_cache=cache)  # a hit: loads
    assert len(pretrainings) == 2
    assert len(list(tmp_path.glob("*.pt"))) == 1
    assert _epochs(plain) == _epochs(stored) == _epochs(found)
    assert plain.pretrain == found.pretrain


def test_runs_that_pretrain_differently_get_their_own_entries(tmp_path, monkeypatch):
    pretrainings = _count_pretrainings(monkeypatch)
    cache = PretrainCache(tmp_path)
    base = make_config("smoke", mode="fixed", epochs=1, threads=1)
    for config in (base, make_config("smoke", mode="autotune", epochs=1, threads=1, xi=2.0)):
        train(config, pretrain_cache=cache)  # the counts and the mode leave pretraining as it is
    assert len(pretrainings) == 1
    for other in (dict(seed=1), dict(beta=5.0), dict(vae_pretrain_epochs=1), dict(env="multiwall"), dict(vae_bf16=True)):
        assert key(make_config("smoke", **{"mode": "fixed", "epochs": 1, "threads": 1, **other}),
                   other.get("env", "nowall")) != key(base, "nowall")


def test_an_unreadable_entry_is_recomputed_and_replaced(tmp_path, monkeypatch):
    config = make_config("smoke", epochs=1, threads=1)
    cache = PretrainCache(tmp_path)
    expected = train(config).pretrain
    path = tmp_path / f"{key(config, 'nowall')}.pt"
    path.write_bytes(b"not a checkpoint")
    assert train(config, pretrain_cache=cache).pretrain == expected
    assert cache.load(key(config, "nowall")).terms == expected
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left behind


def test_runs_that_share_a_vae_seed_share_its_pretraining_and_nothing_else(tmp_path, monkeypatch):
    pretrainings = _count_pretrainings(monkeypatch)
    cache = PretrainCache(tmp_path)
    first, second = (train(make_config("smoke", epochs=1, threads=1, seed=seed, vae_seed=7), pretrain_cache=cache)
                     for seed in (1, 2))
    assert len(pretrainings) == 1 and first.pretrain == second.pretrain
    assert _epochs(first) != _epochs(second)  # the run's own streams follow its seed
    # and the same VAE as a run whose own seed is 7
    assert train(make_config("smoke", epochs=1, threads=1, seed=7), pretrain_cache=cache).pretrain == first.pretrain
    assert len(pretrainings) == 1


def test_a_calibration_pretrains_with_the_runs_threads(tmp_path):
    import torch

    from rig.trainer import pretrain

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        config = make_config("smoke", threads=1)
        assert pretrain(config, PretrainCache(tmp_path)) == train(config).pretrain  # as its own run pretrains
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
