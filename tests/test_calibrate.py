"""``--seed-block auto``: the calibration's choice, its cache, and when it is (not) used.

No timing is asserted: a fake measurement decides the choice, and the real one is only checked
to measure every candidate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxswarm.cli import train as train_cli
from jaxswarm.config import TrainConfig
from jaxswarm.runtime import calibrate
from jaxswarm.runtime import devices as dist
from jaxswarm.runtime.tasks import square_task
from jaxswarm.runtime.training import Checkpointing, run_training

TINY = TrainConfig(rows=2, cols=3, num_uavs=1, episodes=2, max_steps=6, seeds=4, hidden=8)


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(calibrate.CACHE_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache"


def never(*args, **kwargs):
    raise AssertionError("measured, where the cache (or the default) should have answered")


def test_candidates_are_powers_of_four_up_to_sixteen_and_the_seeds_per_device():
    assert calibrate.candidates(1) == [1]
    assert calibrate.candidates(3) == [1]
    assert calibrate.candidates(8) == [1, 4]
    assert calibrate.candidates(32) == [1, 4, 16]


def test_the_fastest_width_is_chosen_cached_and_read_back(cache_dir):
    params, mesh = square_task(TINY).env_params, dist.seed_mesh(1)
    calls, lines = [], []

    def fake(cfg, params, mesh, blocks):
        calls.append(blocks)
        return {1: 100.0, 4: 300.0, 16: 200.0}

    block = calibrate.choose_seed_block(TINY, params, mesh, 16, log=lines.append, measure_fn=fake)
    assert block == 4 and calls == [[1, 4, 16]]
    assert "seed block: 4" in lines[-1] and "16: 200" in lines[-1]
    data = json.loads((cache_dir / calibrate.CACHE_NAME).read_text())
    (machine,) = data
    (entry,) = data[machine].values()
    assert entry["block"] == 4 and entry["shape"]["hidden"] == 8
    assert entry["shape"]["grid"] == [2, 3] and entry["shape"]["seeds_per_device"] == 16
    again = calibrate.choose_seed_block(TINY, params, mesh, 16, log=lines.append, measure_fn=never)
    assert again == 4 and "cached" in lines[-1]
    # another shape (a wider network) is measured again, and both entries stay
    wider = TINY.replace(hidden=16)
    calibrate.choose_seed_block(wider, params, mesh, 16, log=lines.append, measure_fn=fake)
    assert len(calls) == 2
    assert len(json.loads((cache_dir / calibrate.CACHE_NAME).read_text())[machine]) == 2
    # the seed and the seed count do not shape the program: the cache answers
    same = TINY.replace(seed=7, seeds=8, episodes=9)
    assert calibrate.choose_seed_block(same, params, mesh, 16, measure_fn=never) == 4


def test_one_seed_per_device_and_an_unreadable_cache(cache_dir):
    params, mesh = square_task(TINY).env_params, dist.seed_mesh(1)
    assert calibrate.choose_seed_block(TINY, params, mesh, 3, measure_fn=never) == 1
    cache_dir.mkdir(parents=True)
    (cache_dir / calibrate.CACHE_NAME).write_text("{not json")
    fake = lambda cfg, params, mesh, blocks: {b: float(b) for b in blocks}  # noqa: E731
    assert calibrate.choose_seed_block(TINY, params, mesh, 4, measure_fn=fake) == 4
    assert json.loads((cache_dir / calibrate.CACHE_NAME).read_text())  # rewritten, valid


def test_a_width_within_the_margin_of_the_default_is_noise_and_the_default_is_kept(cache_dir):
    params, mesh = square_task(TINY).env_params, dist.seed_mesh(1)
    lines = []
    close = lambda cfg, params, mesh, blocks: {1: 100.0, 4: 109.0, 16: 90.0}  # noqa: E731
    assert (
        calibrate.choose_seed_block(TINY, params, mesh, 16, log=lines.append, measure_fn=close) == 1
    )
    assert "none beats 1 by 10%" in lines[-1] and "4: 109" in lines[-1]
    clear = lambda cfg, params, mesh, blocks: {1: 100.0, 4: 111.0, 16: 90.0}  # noqa: E731
    wider = TINY.replace(hidden=16)  # another shape: measured, not read from the cache
    assert calibrate.choose_seed_block(wider, params, mesh, 16, measure_fn=clear) == 4


def test_the_real_measurement_times_every_candidate():
    params, mesh = square_task(TINY).env_params, dist.seed_mesh(1)
    rates = calibrate.measure(TINY, params, mesh, [1, 4], steps=4, repeats=1)
    assert sorted(rates) == [1, 4]
    assert all(np.isfinite(r) and r > 0 for r in rates.values())


def test_auto_keeps_the_default_for_a_short_run_and_calibrates_a_long_one(monkeypatch, tmp_path):
    task = square_task(TINY)
    monkeypatch.setattr(calibrate, "measure", never)
    short = run_training(TINY, task, devices=1, seed_block="auto", log=lambda line: None)
    assert short.seed_block == 1  # the CPU default: a 4-seed 2x3 run is seconds of work
    monkeypatch.setattr(calibrate, "CALIBRATE_AT_S", 0.0)
    monkeypatch.setattr(calibrate, "measure", lambda cfg, params, mesh, blocks: {1: 5.0, 4: 2.0})
    lines: list[str] = []
    long = run_training(TINY, task, devices=1, seed_block="auto", log=lines.append)
    assert long.seed_block == 1 and any("seed block: 1 (agent" in line for line in lines)
    monkeypatch.setattr(calibrate, "measure", lambda cfg, params, mesh, blocks: {1: 1.0, 4: 2.0})
    monkeypatch.setenv(calibrate.CACHE_ENV, str(tmp_path / "other"))
    assert run_training(TINY, task, devices=1, seed_block="auto", log=print).seed_block == 4
    fixed = run_training(TINY, task, devices=1, seed_block=2, log=lines.append)
    assert fixed.seed_block == 2  # an explicit width is never calibrated


def test_auto_resumes_with_the_width_of_the_checkpoint(tmp_path, monkeypatch):
    task = square_task(TINY)
    folder = tmp_path / "run"
    first = Checkpointing(folder, every_chunks=1)
    run_training(TINY, task, devices=1, seed_block=2, checkpointing=first, chunk_steps=3)
    monkeypatch.setattr(calibrate, "CALIBRATE_AT_S", 0.0)
    monkeypatch.setattr(calibrate, "measure", never)
    again = Checkpointing(folder, every_chunks=1, resume="required")
    resumed = run_training(
        TINY, task, devices=1, seed_block="auto", checkpointing=again, log=lambda line: None
    )
    assert resumed.seed_block == 2


@pytest.mark.parametrize("value", ["0", "two"])
def test_bad_seed_block_is_one_line_exit_2(value, capsys, tmp_path):
    code = train_cli.train_main(["--seed-block", value, "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--seed-block" in err, err


def test_seed_block_flag_takes_auto_or_a_width():
    parse = train_cli.train_parser().parse_args
    assert parse(["--seed-block", "auto"]).seed_block == "auto"
    assert parse(["--seed-block", "8"]).seed_block == 8
    assert parse([]).seed_block is None  # the command passes "auto" for it
