"""collector=ray on a real Ray cluster: a head started here on the loopback address, two remote workers.

The cluster is started with ``ray start --head`` (what a user runs on a head node), both tests join it
by its address, and it is stopped at the end; no Ray process of it may be left behind.
"""
from __future__ import annotations

import functools
import os
import secrets
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensordict.nn import TensorDictModule

from tests.recipes.running import run_recipe_subprocess as run_recipe, scalars
from tests.recipes.test_recipes import ENV_TINY, TINY
from torchrl_fluid.envs.toy import MultiGoalEnv
from torchrl_fluid.modules import VelocityAEConfig, VelocityAutoencoder, save_autoencoder
from torchrl_fluid.training import make_collector, remote_weights_in_sync, whole_episodes

RAY = str(Path(sys.executable).with_name("ray"))
WORKERS, B, HORIZON = 2, 3, 4


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cluster_processes(port: int) -> list[str]:
    """The command lines of the live processes of the Ray cluster whose head listens on ``port`` (they name it)."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            cmd = cmdline.read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # the process ended meanwhile
            continue
        if f"127.0.0.1:{port}" in cmd or f"gcs_server_port={port}" in cmd or f"gcs-address=127.0.0.1:{port}" in cmd:
            found.append(cmd[:120])
    return found


@pytest.fixture(scope="module")
def ray_head(tmp_path_factory):
    """A Ray head on 127.0.0.1 with 2 CPUs; its address. Stopped, and checked gone, afterwards.

    Ray turns token authentication on by default: the cluster's token is a file of this test's
    (``RAY_AUTH_TOKEN_PATH``), which the head, this process and the recipe's subprocess all read,
    as every node of a real cluster reads its copy of the head's token.
    """
    token = tmp_path_factory.mktemp("ray") / "auth_token"
    token.write_text(secrets.token_hex(32))
    before = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    port = free_port()
    subprocess.run([RAY, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
                    "--include-dashboard=false", "--disable-usage-stats"], check=True, capture_output=True,
                   timeout=120)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([RAY, "stop", "--force"], capture_output=True, timeout=120)
        deadline = time.time() + 30
        while cluster_processes(port) and time.time() < deadline:
            time.sleep(0.5)
        if before is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = before
        left = cluster_processes(port)
        assert not left, f"Ray processes left behind: {left}"


def test_ray_workers_deliver_whole_episodes_and_take_new_weights_only_when_told(ray_head):
    linear = torch.nn.Linear(2, 2)  # acts with its bias alone: the action shows which weights a worker holds
    torch.nn.init.zeros_(linear.weight)
    torch.nn.init.constant_(linear.bias, 0.5)
    policy = TensorDictModule(linear, in_keys=["spoon"], out_keys=["action"])
    collector = make_collector({"kind": "ray", "num_workers": WORKERS, "address": ray_head},
                               functools.partial(MultiGoalEnv, batch_size=B, horizon=HORIZON, seed=0), policy,
                               frames_per_batch=WORKERS * B * HORIZON, total_frames=3 * WORKERS * B * HORIZON)
    actions, synced = [], []
    try:
        for i, batch in enumerate(collector):
            assert batch.shape == (WORKERS, B, HORIZON)  # one batch from each worker, stacked
            assert whole_episodes(batch.reshape(-1, HORIZON)) == WORKERS * B
            actions.append(batch["action"])
            if i == 0:
                with torch.no_grad():  # what an optimiser step does: the learner's weights change in place
                    linear.bias.fill_(-0.5)
                synced.append(remote_weights_in_sync(collector, policy))
            if i == 1:
                collector.update_policy_weights_()
                synced.append(remote_weights_in_sync(collector, policy))
    finally:
        collector.shutdown()
    assert len(actions) == 3
    assert torch.all(actions[0] == 0.5) and torch.all(actions[1] == 0.5)
    assert torch.all(actions[2] == -0.5), "update_policy_weights_() did not reach the workers"
    assert synced == [0.0, 1.0]


def test_scoop_recipe_trains_with_two_ray_workers(ray_head, tmp_path):
    """Two iterations of two workers x 4 scenes x 10 steps; the encoder travels to the workers in the env factory
    (an untrained one: what is tested is the collection, not the encoding)."""
    encoder = save_autoencoder(VelocityAutoencoder(VelocityAEConfig.table3((16, 16))), tmp_path / "encoder.pt")
    run = run_recipe("train", tmp_path / "ray", *TINY, *ENV_TINY, "collector=ray", f"collector.address={ray_head}",
                     "collector.num_workers=2", "train.total_frames=160", "logger=csv", "video.enabled=false",
                     "evaluation.scripted=false", "train.eval_every=0", f"encoder.path={encoder}")
    summary = run.summary()
    assert summary["iterations"] == 2 and summary["frames"] == 160
    assert [v for _, v in scalars(run.run_dir, "collector/workers")] == [2, 2]
    assert [v for _, v in scalars(run.run_dir, "collector/whole_episodes")] == [8, 8]  # 2 workers x 4 scenes
    assert [v for _, v in scalars(run.run_dir, "collector/weights_in_sync")] == [1.0, 1.0]
    assert all(torch.isfinite(torch.tensor(v)) for _, v in scalars(run.run_dir, "train/loss_qvalue"))
