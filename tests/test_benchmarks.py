"""The throughput benchmarks under ``benchmarks/`` run at tiny sizes and print the JSON line they document.

What they measure is not checked here (timings belong in the benchmarks, never in tests); that they run,
and that their figures hang together, is: each script is a subprocess with one thread, as a user runs it.
"""
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_fluid.sim import MPM2DConfig, SPH2DConfig

ROOT = Path(__file__).resolve().parents[1]


def last_json_line(script: str, *args: str) -> dict:
    env = {**os.environ, "TI_CPU_MAX_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *args], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_train2d_prints_the_split_and_the_updates_matrix_products():
    res = last_json_line("train2d.py", "--steps", "2", "--updates", "2", "--iterations", "1",
                         "train.env_batch_size=2", "env.max_steps=10", "taichi.num_threads=1", "torch_threads=1",
                         "train.compile=false")  # a minute's compile: tests/training/test_compiled_update.py has it
    assert set(res["split_ms"]) == {"simulator", "env_layer", "transforms", "scripted", "velocity_encoding", "policy"}
    for key in ("train_frames_per_s", "collect_frames_per_s", "env_steps_per_s", "update_ms", "update_gemm_ms"):
        assert math.isfinite(res[key]) and res[key] > 0, key
    # the matrix products are part of an update; Table 5's widths on 32 x 8 tuples are over a GFLOP
    assert res["update_gemm_ms"] < res["update_ms"]
    assert 1.0 < res["update_gemm_gflop"] < 10.0
    assert abs(res["collect_fraction_of_env"] - res["collect_frames_per_s"] / res["env_steps_per_s"]) < 0.01
    assert "update_compiled_ms" not in res  # eager only: nothing to compare


def test_train2d_alternates_what_it_compares_and_pairs_the_differences():
    spec = importlib.util.spec_from_file_location("train2d", ROOT / "benchmarks" / "train2d.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    order = []
    times = mod.alternated_times({"a": lambda: order.append("a"), "b": lambda: order.append("b")}, 4)
    assert order == ["b", "a", "a", "b", "b", "a", "a", "b"]  # each order in turn
    assert {k: len(v) for k, v in times.items()} == {"a": 4, "b": 4} and min(times["a"] + times["b"]) >= 0
    mean, stderr = mod.paired_difference([3.0, 5.0, 4.0], [1.0, 2.0, 3.0])
    assert mean == pytest.approx(2.0) and stderr == pytest.approx(1.0 / 3 ** 0.5)  # differences 2, 3, 1
    assert math.isnan(mod.paired_difference([1.0], [0.5])[1])


def test_gym_vector_prints_both_modes_and_their_ratio():
    res = last_json_line("gym_vector.py", "--num-envs", "1", "--steps", "1", "--blocks", "1", "--torch-threads", "1")
    per_s = res["steps_per_s"]
    assert set(per_s) == {"vector_entry_point", "sync"} and min(per_s.values()) > 0
    assert res["num_envs"] == 1  # one sync env: each of its envs compiles its own simulator
    assert abs(res["batched_over_sync"] - per_s["vector_entry_point"] / per_s["sync"]) < 0.01


def test_sph2d_prints_both_solvers_and_their_ratios():
    res = last_json_line("sph2d.py", "--resolution", "64", "--batches", "1", "--rounds", "1")
    # the scene's own substeps (stiffness 800, gravity 40, the config's viscosity), not the config's maxima
    cfg = SPH2DConfig(resolution=64)
    own = cfg.scene_substeps(torch.tensor([800.0]), torch.tensor([40.0]), torch.tensor([cfg.viscosity]))
    assert res["sph_substeps_per_control_step"] == int(own[0]) < cfg.num_substeps
    assert res["mpm_substeps_per_control_step"] == MPM2DConfig(resolution=64).num_substeps
    n, sph, mpm = res["particles_per_scene"], res["env_steps_per_s"]["1"], res["mpm_env_steps_per_s"]["1"]
    assert n > 0 and sph > 0 and mpm > 0
    # particle-steps are particles x substeps per control step x control steps per second
    assert abs(res["particle_steps_per_s"]["1"] / (n * res["sph_substeps_per_control_step"] * sph) - 1) < 0.01
    assert abs(res["ratio_vs_mpm"]["1"] - sph / mpm) < 1e-3 * max(1.0, sph / mpm)


def test_buoyancy2d_prints_fractions_errors_and_the_waters_energy():
    # the simulator of test_floating_mpm's 64^2 part (4 scenes, a 0.12 pool): compiled once for both
    ratios = ("0.3", "0.5", "0.7", "0.9")
    same = ("--solvers", "mpm", "--resolutions", "64", "--ratios", *ratios, "--water-depth", "0.12",
            "--starts", "surface")
    res = last_json_line("buoyancy2d.py", *same, "--steps", "10", "--measure", "5", "--energy-every", "5")
    key = "mpm64_surface"
    fractions = res["fractions"][key]
    assert len(fractions) == 4 and all(0.0 <= f <= 1.0 for f in fractions)
    # the largest error is the largest distance from Archimedes (fraction = density ratio)
    assert abs(res["max_abs_error"][key] - max(abs(f - float(r)) for f, r in zip(fractions, ratios))) < 1e-3
    energy = res["kinetic_energy"][key]
    assert set(energy) == {"5", "10"} and all(len(e) == 4 and min(e) >= 0 for e in energy.values())
    # --energy-every 0 reads no energy, and says so
    quiet = last_json_line("buoyancy2d.py", *same, "--steps", "2", "--measure", "1", "--energy-every", "0")
    assert quiet["kinetic_energy"] == {} and len(quiet["fractions"][key]) == 4


def test_energy2d_prints_the_kinetic_energy_over_the_energy_put_in():
    res = last_json_line("energy2d.py", "--resolutions", "64", "--steps", "10", "--every", "5")
    assert res["crowd_relax"] == MPM2DConfig.crowd_relax
    ratios = res["kinetic_over_input"]["64"]
    assert set(ratios) == {"5", "10"} and all(r >= 0 for r in ratios.values())
    # a disc of radius 0.06 at 1 m/s: half its mass (its area, water density 1) times 1 m^2/s^2
    assert abs(res["energy_in"]["64"] - 0.5 * 3.14159 * 0.06**2) < 0.15 * res["energy_in"]["64"]
    assert res["max_over_input"]["64"] == max(ratios.values())
    # the whole mechanical energy above the pool at rest: at most what was put in, and kinetic is part of it
    totals = res["total_over_input"]["64"]
    assert set(totals) == {"5", "10"} and all(ratios[t] - 0.05 <= totals[t] <= 1.05 for t in totals), (ratios, totals)


def test_crowding2d_prints_the_fullest_cells():
    res = last_json_line("crowding2d.py", "--steps", "10", "--every", "5")
    assert set(res["most_in_a_cell"]) == {"5", "10"}
    for step, most in res["most_in_a_cell"].items():
        # a pool of 4 particles per cell has cells of at least 4; the fullest cell's distinct positions are at most its count
        assert all(m >= 4 for m in most)
        assert all(0 < d <= m for d, m in zip(res["distinct_positions"][step], most))
        assert all(c >= 0 for c in res["crowded_cells"][step])


def test_compare_revisions_reads_every_number_of_a_benchmarks_json_line():
    spec = importlib.util.spec_from_file_location("compare_revisions", ROOT / "benchmarks" / "compare_revisions.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    line = mod.last_json("warm-up 1.2 s\n{\"a\": 1, \"b\": {\"1\": 0.5, \"8\": 2}, \"name\": \"x\", \"ok\": true}\n", "t")
    assert mod.flatten(line) == {"a": 1.0, "b.1": 0.5, "b.8": 2.0}  # numbers only, keyed by their path
    with pytest.raises(RuntimeError, match="printed no JSON line"):
        mod.last_json("no json here\n", "the run")
