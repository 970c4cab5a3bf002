"""3D multi-solid music player (the paper's section 5.5): two spouts push three balls onto seven note keys.

Our readings of the paper:

* **Scene**: the 3D box with seven note keys (Do ... Ti along +x, 0.12 m
  under the ceiling) and a strainer, a horizontal mesh that "catches the
  dropped balls without affecting the flow of water". The strainer sits at
  0.2 m (``STRAINER_HEIGHT``), above the nozzles (8 cm at 80 cells, 14 cm at
  40), so a ball that falls comes to rest on it inside the jets' reach. No
  pool, no cuboid; the floor drains into the spouts. 1000 control steps of
  0.006 s (Table 10), so an episode lasts 6 s.
* **Start**: the three balls start at rest left to right above the spouts:
  ball i near x0 + (i + 1)/4 of the spouts' x range (+- 20% of the
  spacing), at 30-50% of the height between the strainer and the keys'
  bottom face, 30-70% of the spouts' z range (as
  :meth:`~torchrl_fluid.envs.balance.Balance3D.draw_targets` draws them). A
  reset tensordict's ``"ball_start"`` (B, 3, 3) and ``"ball_start_velocity"``
  (B, 3, 3) set them instead (checked: inside the walls, above the strainer,
  below the keys, not overlapping).
* **Script** per episode (:class:`~torchrl_fluid.envs.music.MusicScript`):
  by default a random one (training: the paper draws a random next note once
  one is played; we draw uniformly random keys at ``note_start`` + i x an
  interval drawn per episode from ``note_interval``, as many notes as fit the
  episode); or a fixed script, a melody name, a list of them (one drawn per
  episode), or ``melodies=`` (one of those shipped melodies per episode). The
  convention for held-out evaluation: train on random scripts, test on
  :data:`~torchrl_fluid.envs.music.MELODIES`. A reset tensordict's
  ``"script_keys"`` (B, L) int64 (padded with -1) and ``"script_times"`` (B, L)
  give the reset scenes' scripts; :meth:`set_script` changes them online.
  Every script must fit the episode (each window closes before the end).
* **Task entries** (the reward's, :func:`~torchrl_fluid.envs.rewards3d.music_reward`):
  ``note_key``, ``note_time``, ``note_x``, ``target_ball`` (B, 1) of the note
  in force *during* the step that led to the tensordict (at reset: the first
  note), so the post-step tensordict alone gives the step's reward and a
  relabeller can pass other values as ``task``. When a note ends, the next
  one shows in the following step's tensordict. ``note_x`` is the x of the
  key's centre in the scene's own simulator (the walls, and so the keys, move
  by a few millimetres with the resolution); the target-ball rule uses the
  centres of the distribution's first resolution.
* **Progress** (:class:`~torchrl_fluid.envs.music.MusicPlayer`): after the
  reward, the step's key hits advance the script; a random script's notes
  and the start positions come from separate random streams, so a seed gives
  the same physics whatever the script.
* **Metric** ``hit_rate`` (B, 1): notes played right inside their window
  over the script's notes; ``notes_right`` and ``notes_done`` (B, 1) int64
  count the right notes and the notes consumed (right, wrong or missed).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Unbounded

from ..sim import MPM3DConfig
from .base3d import FluidSpoutEnv3D
from .music import MELODIES, MUSIC_CONTROL_DT, MUSIC_EPISODE_STEPS, MusicPlayer, MusicScript, key_centres, load_melody
from .rewards3d import MUSIC_REWARD, MusicRewardConfig, music_reward

NUM_BALLS_3D = 3
#: y (m) of the strainer: above the nozzles of every resolution from 25 cells up, so a dropped ball rests in the jets.
STRAINER_HEIGHT = 0.2
#: Fractions of the height between the strainer and the keys' bottom face spanned by the start positions.
START_HEIGHT = (0.3, 0.5)
#: The task entries of a post-step tensordict (what the reward reads besides the state).
TASK_KEYS = ("note_key", "note_time", "note_x", "target_ball")
#: Default of random scripts: first note time (s) and the range the interval between notes is drawn from (s).
NOTE_START = 0.8
NOTE_INTERVAL = (0.5, 0.8)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


class MusicPlayer3D(FluidSpoutEnv3D):
    """Play a music script on seven note keys with three balls and two water spouts (section 5.5).

    * Action: (B, 8) in [-1, 1] (or (B, 2, 4)), as every 3D env: per spout
      the accelerations of (x_X, x_Z, w_XY) scaled to Table 10's bounds and
      the out-flux; out-of-range values are clipped, NaN/inf and wrong shapes
      raise ValueError.
    * Observation: as :class:`~torchrl_fluid.envs.base3d.FluidSpoutEnv3D`
      with the keys' ``key_hits`` / ``key_hit_time`` (B, 7, 3), plus the task
      entries (:data:`TASK_KEYS`, each (B, 1)), ``hit_rate`` (B, 1),
      ``notes_right`` and ``notes_done`` (B, 1) int64.
    * Reward: :func:`~torchrl_fluid.envs.rewards3d.music_reward` (equation 12)
      of the post-step tensordict. Metric: ``hit_rate``.
    * Episode end: truncation after ``max_steps`` (1000) or a divergence.

    Args:
        batch_size: scenes.
        script: None (random scripts, or one of ``melodies`` per episode), "random",
            a :class:`MusicScript`, a melody name (:data:`MELODIES`), or a
            sequence of them (one drawn uniformly per episode).
        melodies: names of shipped melodies, one drawn per episode (instead of ``script``).
        note_start: random scripts: time of the first note (s).
        note_interval: random scripts: seconds between notes, a number or a
            (low, high) range drawn per episode.
        reward: the equation's coefficients and timing window (also the window of the script's progress).
        reselect_every_step: re-choose the target ball every step instead of once per note.
        max_steps: control steps per episode (Table 10: 1000).
        sim_kwargs: other :class:`~torchrl_fluid.sim.MPM3DConfig` fields; the env
            sets ``keys=True``, ``strainer_height=0.2`` and ``control_dt=0.006``
            unless given (keys are required, and so is a strainer above the nozzles).
        **kwargs: see :class:`~torchrl_fluid.envs.base3d.FluidSpoutEnv3D`
            (distribution, obs_grid, seed, device).
    """

    metric_name = "hit_rate"
    gym_keys = FluidSpoutEnv3D.gym_keys + ("time",) + TASK_KEYS

    def __init__(self, batch_size: int = 1, *, script=None, melodies: Sequence[str] | None = None,
                 note_start: float = NOTE_START, note_interval=NOTE_INTERVAL,
                 reward: MusicRewardConfig = MUSIC_REWARD, reselect_every_step: bool = False,
                 max_steps: int = MUSIC_EPISODE_STEPS, sim_kwargs: dict | None = None, **kwargs):
        if not isinstance(reward, MusicRewardConfig):
            raise ValueError(f"reward must be a MusicRewardConfig; got {type(reward).__name__}")
        if not isinstance(reselect_every_step, bool):
            raise ValueError(f"reselect_every_step must be True or False; got {reselect_every_step!r}")
        if "num_balls" in kwargs:
            raise ValueError("MusicPlayer3D always has 3 balls (the paper's benchmark); num_balls is not an option")
        if script is not None and melodies is not None:
            raise ValueError("give either script or melodies, not both (melodies=[...] draws one melody per episode)")
        sim_kwargs = {"keys": True, "strainer_height": STRAINER_HEIGHT, "control_dt": MUSIC_CONTROL_DT,
                      **(sim_kwargs or {})}
        if sim_kwargs["keys"] is not True:
            raise ValueError(f"the music player needs the note keys: sim_kwargs keys must be True; "
                             f"got {sim_kwargs['keys']!r}")
        self.reward_config = reward
        self.reselect_every_step = reselect_every_step
        self._script_args = (script, melodies, note_start, note_interval)
        self._script_gen = torch.Generator()
        super().__init__(batch_size, num_balls=NUM_BALLS_3D, max_steps=max_steps, sim_kwargs=sim_kwargs, **kwargs)
        B, N = self.batch_size[0], NUM_BALLS_3D
        self._script_gen.manual_seed(self._script_seed())
        # key centres along x of each resolution's simulator (the walls move by millimetres with the resolution)
        self._variant_key_x = torch.stack([key_centres(sim.cfg.key_boxes)[:, 0] for sim in self.pool.sims])
        self._key_x = self._variant_key_x[0].expand(B, -1).clone()
        self.player = MusicPlayer(B, self._variant_key_x[0], window=reward.window, control_dt=self.control_dt,
                                  reselect_every_step=reselect_every_step)
        self._last_balls = torch.zeros(B, N, 13)
        self._last_mask = torch.zeros(B, N, dtype=torch.bool)
        self._last_time = torch.zeros(B)
        self._last_step = torch.zeros(B, dtype=torch.int64)

    # ------------------------------------------------------------- options
    def _check_options(self, cfg: MPM3DConfig) -> None:
        """Check the scene (strainer, keys) for every resolution and the script options, before any build."""
        self.control_dt = float(cfg.control_dt)
        self.duration = self.max_steps * self.control_dt
        self.num_keys_cfg = cfg.num_keys
        if cfg.strainer_height is None:
            raise ValueError("the music player needs a strainer to catch the dropped balls: "
                             "sim_kwargs strainer_height must be a height in metres (default 0.2), not None")
        kw = {k: getattr(cfg, k) for k in ("domain", "keys", "num_keys", "key_height", "key_thickness", "spout_height")}
        for res in self.distribution.resolutions:
            c = MPM3DConfig(resolution=res, **kw)
            key_bottom = c.key_boxes[0][1]
            if not c.nozzle_height < cfg.strainer_height < key_bottom:
                raise ValueError(f"strainer_height must lie between the nozzles ({c.nozzle_height:.3f} m) "
                                 f"and the keys' bottom face ({key_bottom:.3f} m) at resolution {res}; "
                                 f"got {cfg.strainer_height}")
        lo, hi = cfg.walls()
        (px0, pz0, _), (px1, pz1, _) = cfg.position_bounds
        key_bottom = cfg.key_boxes[0][1]
        gap = key_bottom - cfg.strainer_height
        self.start_region = torch.tensor([px0, cfg.strainer_height + START_HEIGHT[0] * gap, pz0,
                                          px1, cfg.strainer_height + START_HEIGHT[1] * gap, pz1])
        self._walls = (torch.tensor(lo), torch.tensor(hi))
        self._strainer, self._key_bottom = float(cfg.strainer_height), float(key_bottom)
        self._source = self._script_source(*self._script_args)
        self._default_source = self._source

    @property
    def key_bottom(self) -> float:
        """y (m) of the keys' bottom face: the height a ball must reach to play a note."""
        return self._key_bottom

    @property
    def strainer_height(self) -> float:
        """y (m) of the strainer that catches dropped balls."""
        return self._strainer

    def _script_source(self, script, melodies=None, note_start=None, note_interval=None):
        """("random", start, (lo, hi)) or ("fixed", scripts): checked; ValueError naming what is valid."""
        valid = (f"valid: None or 'random' (random scripts), a MusicScript, a melody name {list(MELODIES)}, "
                 f"or a non-empty list of them (one drawn per episode)")
        if melodies is not None:
            if isinstance(melodies, str) or not isinstance(melodies, Sequence) or not melodies \
                    or not all(isinstance(m, str) for m in melodies):
                raise ValueError(f"melodies must be a non-empty list of melody names from {list(MELODIES)}; "
                                 f"got {melodies!r}")
            script = list(melodies)
        if script is None or (isinstance(script, str) and script == "random"):
            if note_start is None:  # set_task: the constructor's random settings
                _, _, note_start, note_interval = self._script_args
            return ("random", *self._random_settings(note_start, note_interval))
        items = [script] if isinstance(script, (str, MusicScript)) else script
        if not isinstance(items, Sequence) or not items:
            raise ValueError(f"unknown script {script!r}; {valid}")
        scripts = []
        for s in items:
            if isinstance(s, str):
                s = load_melody(s)
            elif not isinstance(s, MusicScript):
                raise ValueError(f"unknown script {s!r}; {valid}")
            scripts.append(self._checked_script(s))
        return ("fixed", tuple(scripts))

    def _random_settings(self, note_start, note_interval):
        if isinstance(note_start, bool) or not isinstance(note_start, (int, float)) or not 0 <= note_start < math.inf:
            raise ValueError(f"note_start must be a number of seconds >= 0; got {note_start!r}")
        if isinstance(note_interval, (int, float)) and not isinstance(note_interval, bool):
            note_interval = (note_interval, note_interval)
        try:
            lo, hi = (float(v) for v in note_interval)
        except (TypeError, ValueError):
            raise ValueError(f"note_interval must be seconds > 0 or a (low, high) range; "
                             f"got {note_interval!r}") from None
        if not 0 < lo <= hi < math.inf:
            raise ValueError(f"note_interval must be seconds > 0 or a (low, high) range with 0 < low <= high; "
                             f"got {note_interval!r}")
        window = self.reward_config.window
        if note_start + window > self.duration + 1e-9:
            raise ValueError(f"random scripts start at note_start={note_start} s, whose window ({window} s) "
                             f"closes past the episode's {self.duration:.3f} s "
                             f"(max_steps={self.max_steps} x {self.control_dt} s): "
                             f"lower note_start or raise max_steps")
        return float(note_start), (lo, hi)

    def _checked_script(self, s: MusicScript, offset: float = 0.0) -> MusicScript:
        """``s`` if it fits the keys and the episode (from ``offset`` seconds on); ValueError otherwise."""
        if max(s.keys) >= self.num_keys_cfg:
            raise ValueError(f"script {s.name!r} uses key {max(s.keys)} but the scene has {self.num_keys_cfg} keys "
                             f"(0..{self.num_keys_cfg - 1})")
        window = self.reward_config.window
        if offset + s.times[-1] + window > self.duration + 1e-9:
            left = f" ({self.duration - offset:.3f} s left after {offset:.3f} s)" if offset else ""
            raise ValueError(f"script {s.name!r} is past the episode: its last note at {s.times[-1]:.3f} s "
                             f"+ window {window} s ends after the episode's {self.duration:.3f} s{left} "
                             f"(max_steps={self.max_steps} x {self.control_dt} s)")
        return s

    # ------------------------------------------------------------- scripts
    def _draw_script(self) -> MusicScript:
        """One script of the current source, with the script stream."""
        kind = self._source[0]
        g = self._script_gen
        if kind == "fixed":
            scripts = self._source[1]
            return scripts[int(torch.randint(len(scripts), (1,), generator=g))] if len(scripts) > 1 else scripts[0]
        start, (lo, hi) = self._source[1], self._source[2]
        interval = lo + (hi - lo) * float(torch.rand((), generator=g))
        room = self.duration - self.reward_config.window - start
        n = int(math.floor(room / interval + 1e-9)) + 1
        while n > 1 and start + (n - 1) * interval + self.reward_config.window > self.duration:
            n -= 1
        return MusicScript.random(n, g, start=start, interval=interval, num_keys=self.num_keys_cfg)

    def set_task(self, script) -> None:
        """Fix the script source of every future episode (the forms of ``script=``); None: back to the constructor's."""
        self._source = self._default_source if script is None else self._script_source(script)

    def set_script(self, script, env_ids=None) -> None:
        """Play ``script`` from now on in the scenes ``env_ids`` (default: all), restarting their progress.

        The script's times count from the moment it is set (at reset, from
        the episode's start); it must fit what is left of the episode.
        ``script`` is a :class:`MusicScript` or a melody name for every named
        scene, or a list with one per scene. The target ball is chosen from
        the scenes' last observed state; their next tensordicts carry the
        new script's first note. Later episodes draw from the env's script
        source again (see :meth:`set_task`).
        """
        B = self.batch_size[0]
        ids = torch.arange(B) if env_ids is None else torch.as_tensor(env_ids, dtype=torch.long).reshape(-1)
        if ids.numel() == 0 or bool(((ids < 0) | (ids >= B)).any()):
            raise ValueError(f"env_ids must name scenes in [0, {B - 1}]; got {ids.tolist()}")
        items = [script] * ids.numel() if isinstance(script, (str, MusicScript)) else script
        if isinstance(items, str) or not isinstance(items, Sequence) or len(items) != ids.numel():
            raise ValueError(f"set_script needs a MusicScript or melody name, or a list of one per scene "
                             f"({ids.numel()}); got {script!r}")
        shifted = []
        for b, s in zip(ids.tolist(), items):
            if isinstance(s, str):
                s = load_melody(s)
            elif not isinstance(s, MusicScript):
                raise ValueError(f"set_script needs MusicScripts or melody names {list(MELODIES)}; got {s!r}")
            now = float(self._last_time[b])
            self._checked_script(s, offset=now)
            shifted.append(MusicScript(s.keys, tuple(now + t for t in s.times), s.name, s.num_keys))
        self.player.reset(shifted, self._last_balls, self._last_mask, env_ids=ids)

    @staticmethod
    def script_entries(scripts: Sequence[MusicScript]) -> dict:
        """``{"script_keys": (B, L) int64, "script_times": (B, L)}`` of one script per scene, padded with key -1."""
        L = max(len(s) for s in scripts)
        keys = torch.full((len(scripts), L), -1, dtype=torch.int64)
        times = torch.zeros(len(scripts), L)
        for i, s in enumerate(scripts):
            keys[i, : len(s)] = torch.tensor(s.keys)
            times[i, : len(s)] = torch.tensor(s.times)
        return {"script_keys": keys, "script_times": times}

    def _scripts_from(self, td: TensorDictBase, ids: torch.Tensor) -> list[MusicScript] | None:
        """The reset tensordict's scripts of the scenes ``ids`` (None when it holds none)."""
        has_k, has_t = "script_keys" in td.keys(), "script_times" in td.keys()
        if not (has_k or has_t):
            return None
        if not (has_k and has_t):
            raise ValueError("a reset tensordict's script needs both script_keys (B, L) int "
                             "and script_times (B, L) seconds")
        keys, times = torch.as_tensor(td.get("script_keys")), torch.as_tensor(td.get("script_times"))
        B = self.batch_size[0]
        if keys.dim() != 2 or keys.shape[0] != B or keys.shape != times.shape:
            raise ValueError(f"script_keys and script_times must both have shape ({B}, L); "
                             f"got {tuple(keys.shape)} and {tuple(times.shape)}")
        if keys.dtype.is_floating_point or keys.dtype == torch.bool:
            raise ValueError(f"script_keys must be integers (key indices 0..{self.num_keys_cfg - 1}, -1 pads); "
                             f"got {keys.dtype}")
        out = []
        for b in ids.tolist():
            row, t = keys[b], times[b]
            n = int((row >= 0).sum())
            if bool((row[n:] != -1).any()) or bool((row[:n] < 0).any()):
                raise ValueError(f"script_keys of scene {b} must be key indices followed only by -1 padding; "
                                 f"got {row.tolist()}")
            s = MusicScript(tuple(int(k) for k in row[:n]), tuple(float(v) for v in t[:n]), "given", self.num_keys_cfg)
            out.append(self._checked_script(s))
        return out

    # ------------------------------------------------------------------ specs
    def _task_specs(self) -> dict:
        B, K = self.batch_size[0], self.num_keys_cfg
        return dict(
            note_key=Bounded(-1, K - 1, (B, 1), dtype=torch.int64),
            note_time=Unbounded((B, 1), dtype=torch.float32),
            note_x=Unbounded((B, 1), dtype=torch.float32),
            target_ball=Bounded(-1, NUM_BALLS_3D - 1, (B, 1), dtype=torch.int64),
            hit_rate=Bounded(0.0, 1.0, (B, 1), dtype=torch.float32),
            notes_right=Unbounded((B, 1), dtype=torch.int64),
            notes_done=Unbounded((B, 1), dtype=torch.int64),
        )

    def task(self) -> dict:
        """The task entries (:data:`TASK_KEYS`, (B, 1) each) of the note in force now."""
        task = self.player.task()
        key = task["note_key"]
        x = self._key_x.gather(1, key.clamp(min=0))
        task["note_x"] = torch.where(key >= 0, x, torch.zeros_like(x))
        task["note_time"] = task["note_time"].float()
        return task

    def _progress(self) -> dict:
        p = self.player
        return dict(hit_rate=p.hit_rate().unsqueeze(-1), notes_right=p.correct.clone().unsqueeze(-1),
                    notes_done=p.next_index.clone().unsqueeze(-1))

    def _task_entries(self) -> dict:
        return {**self.task(), **self._progress()}

    # ------------------------------------------------------------------ reset
    def draw_starts(self, n: int) -> torch.Tensor:
        """(n, 3, 3) start positions, left to right above the spouts (see the module's docstring)."""
        g = self._generator
        c = self.start_region
        size = c[3:] - c[:3]
        N = NUM_BALLS_3D
        spacing = size[0] / (N + 1)
        slot = torch.arange(1, N + 1, dtype=torch.float32)
        x = c[0] + slot * spacing + (torch.rand(n, N, generator=g) - 0.5) * 0.4 * spacing
        y = c[1] + size[1] * torch.rand(n, N, generator=g)
        z = c[2] + size[2] * (0.3 + 0.4 * torch.rand(n, N, generator=g))
        return torch.stack([x, y, z], -1)

    def _given_start(self, td: TensorDictBase | None, key: str, ids: torch.Tensor) -> torch.Tensor | None:
        if td is None or key not in td.keys():
            return None
        B, N = self.batch_size[0], NUM_BALLS_3D
        v = torch.as_tensor(td.get(key))
        if tuple(v.shape) != (B, N, 3) or not v.dtype.is_floating_point:
            raise ValueError(f"{key} must be a float tensor of shape ({B}, {N}, 3) (x, y, z per ball); "
                             f"got {tuple(v.shape)} {v.dtype}")
        v = v[ids].float()
        if not torch.isfinite(v).all():
            raise ValueError(f"{key} must be finite")
        return v

    def _check_starts(self, pos: torch.Tensor, radius: torch.Tensor) -> None:
        """ValueError unless every ball is inside the walls, above the strainer, below the keys and apart."""
        lo, hi = self._walls
        r = radius[..., None]
        low = lo.clone()
        low[1] = self._strainer
        high = hi.clone()
        high[1] = self._key_bottom
        if not bool(((pos - r >= low) & (pos + r <= high)).all()):
            raise ValueError(f"ball_start must keep each ball (radius {float(radius.max()):.3f} m) inside x in "
                             f"[{lo[0]:.3f}, {hi[0]:.3f}], z in [{lo[2]:.3f}, {hi[2]:.3f}] and between the strainer "
                             f"(y = {self._strainer:.3f}) and the keys' bottom face (y = {self._key_bottom:.3f}); "
                             f"got {pos.tolist()}")
        d = (pos[:, :, None] - pos[:, None]).norm(dim=-1)
        reach = radius[:, :, None] + radius[:, None]
        off = ~torch.eye(pos.shape[1], dtype=torch.bool)
        if bool(((d < reach) & off).any()):
            raise ValueError(f"ball_start places overlapping balls (centres closer than the sum of their radii); "
                             f"got {pos.tolist()}")

    def _before_reset(self, ids: torch.Tensor, params, tensordict: TensorDictBase | None):
        """Start positions (drawn or given) at rest (or given velocities), and the reset scenes' scripts."""
        n, N = int(ids.numel()), NUM_BALLS_3D
        if tensordict is not None and "task" in tensordict.keys():
            raise ValueError("MusicPlayer3D takes its script in a reset tensordict as script_keys (B, L) and "
                             "script_times (B, L), not 'task' (or use set_task / set_script)")
        pos = self._given_start(tensordict, "ball_start", ids)
        pos = self.draw_starts(n) if pos is None else pos
        self._check_starts(pos, params.ball_radius.float())
        vel = self._given_start(tensordict, "ball_start_velocity", ids)
        vel = torch.zeros(n, N, 3) if vel is None else vel
        scripts = self._scripts_from(tensordict, ids) if tensordict is not None else None
        self._pending_scripts = [self._draw_script() for _ in range(n)] if scripts is None else scripts
        self._pending_start = (pos, vel)
        return params.replace(ball_position=pos.clone(), ball_velocity=vel.clone())

    def _store_reset(self, ids: torch.Tensor, params, variant: torch.Tensor, tensordict: TensorDictBase | None) -> None:
        """Record z, the scenes' key positions and start their scripts (the target ball from the start state)."""
        super()._store_reset(ids, params, variant, tensordict)
        pos, vel = self._pending_start
        self._key_x[ids] = self._variant_key_x[self.pool.assigned[ids]]
        self._last_balls[ids] = 0.0
        self._last_balls[ids, :, 0:3] = pos
        self._last_balls[ids, :, 3] = 1.0
        self._last_balls[ids, :, 7:10] = vel
        self._last_mask[ids] = torch.arange(NUM_BALLS_3D) < params.num_balls.reshape(-1, 1)
        self._last_time[ids] = 0.0
        self.player.reset(self._pending_scripts, self._last_balls, self._last_mask, env_ids=ids)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        out = super()._reset(tensordict, **kwargs)
        self._remember(out)
        return out

    # ------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The step's reward under the note in force, then the script advances with the step's key hits."""
        out = super()._step(tensordict)
        self.player.step(out)
        out.update(self._progress())
        self._remember(out)
        return out

    def _remember(self, td: TensorDictBase) -> None:
        self._last_balls = td.get("balls").clone()
        self._last_mask = td.get("ball_mask").clone()
        self._last_time = td.get("time").reshape(-1).clone()

    def reward_fn(self, next_td: TensorDictBase, task=None) -> torch.Tensor:
        """Equation 12 of a post-step tensordict under ``task`` (a mapping of any :data:`TASK_KEYS`;
        default: its own).
        """
        return music_reward(next_td, task, self.reward_config)

    # ---------------------------------------------------------------- seeding
    def _script_seed(self) -> int:
        return int(torch.randint(2**62, (1,), generator=self._generator))

    def _set_seed(self, seed: int | None) -> None:
        super()._set_seed(seed)
        self._script_gen.manual_seed(self._script_seed())

    # ----------------------------------------------------------------- metric
    def episode_metric(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) correct-hit rate of the tensordict's episode so far."""
        return td.get("hit_rate").reshape(-1).float()

    def metric_settled(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) bool: the script is over (no note in force), so the hit rate is final."""
        return (td.get("note_key") < 0).reshape(-1)
