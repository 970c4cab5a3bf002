"""Music scripts of the music player (section 5.5): notes, target times, the target ball, progress, hit rate.

A :class:`MusicScript` is a sequence of notes (the seven keys Do Re Mi Fa Sol
La Ti, indices 0..6 along +x) with target times t* in seconds since reset.
Four short public-domain melodies ship as JSON files in ``melodies/``
(:data:`MELODIES`, :func:`load_melody`); each fits a 1000-step episode of
0.006 s (6 s).

:class:`MusicPlayer` follows B scenes through their scripts and writes the
task entries that :func:`~torchrl_fluid.envs.rewards3d.music_reward` reads:
"note_key" (B, 1) int64 (-1 when the script is over), "note_time" (B, 1),
"note_x" (B, 1) (the x of the key's centre) and "target_ball" (B, 1) int64.
The pure functions under it (:func:`select_target_ball`,
:func:`note_outcome`) are batched torch.

Readings of the paper, each written where it is used:

* Target ball (:func:`select_target_ball`): "a neighbourhood around the next
  key note using a threshold of distance along the x-axis" is
  |x_ball - x_key| <= ``neighbourhood`` (0.15 m, about 0.7 of the key pitch,
  not given by the paper); inside it the lowest ball wins, otherwise the ball
  nearest in x; positions are predicted ``lookahead_steps`` (5) control steps
  ahead from the velocity (linear, without gravity). The ball is chosen when
  a note becomes the next one and kept until the script moves on
  (``reselect_every_step=True`` re-chooses it every step instead).
* A note is consumed by the target ball's first key hit inside its window
  [t* - dt, t* + dt] (right or wrong key), or when the window has closed
  without one. A hit before the window is penalised (r_over) but does not
  consume the note, so the ball may still play it on time. Hits of the other
  balls do not move the script.
* Correct-hit rate: notes whose key the target ball hit inside the window,
  over the script's notes.
"""
from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources

import torch

NOTE_NAMES = ("Do", "Re", "Mi", "Fa", "Sol", "La", "Ti")
#: Note outcomes of :func:`note_outcome`.
PENDING, RIGHT, WRONG, MISSED = 0, 1, 2, 3
#: Table 10: seconds per control step of the music player.
MUSIC_CONTROL_DT = 0.006
#: Table 10: control steps per episode (6 s).
MUSIC_EPISODE_STEPS = 1000
DEFAULT_WINDOW = 0.15
DEFAULT_NEIGHBOURHOOD = 0.15
DEFAULT_LOOKAHEAD_STEPS = 5


def _note_index(note, num_keys: int) -> int:
    if isinstance(note, str):
        if note not in NOTE_NAMES[:num_keys]:
            raise ValueError(f"unknown note {note!r}; valid notes: {list(NOTE_NAMES[:num_keys])} or key indices 0..{num_keys - 1}")
        return NOTE_NAMES.index(note)
    if isinstance(note, bool) or not isinstance(note, int) or not 0 <= note < num_keys:
        raise ValueError(f"unknown note {note!r}; valid notes: {list(NOTE_NAMES[:num_keys])} or key indices 0..{num_keys - 1}")
    return int(note)


@dataclass(frozen=True)
class MusicScript:
    """Notes as key indices (0 = Do ... 6 = Ti, along +x) and their target times in seconds.

    Build it with :meth:`from_notes` (names or indices); construction
    validates: non-empty, as many times as notes, times finite, >= 0 and
    strictly increasing, keys in range.
    """

    keys: tuple
    times: tuple
    name: str = ""
    num_keys: int = 7

    def __post_init__(self):
        if not isinstance(self.num_keys, int) or not 1 <= self.num_keys <= len(NOTE_NAMES):
            raise ValueError(f"num_keys must be an int in [1, {len(NOTE_NAMES)}]; got {self.num_keys!r}")
        if len(self.keys) == 0:
            raise ValueError("a music script needs at least one note; got an empty one")
        if len(self.keys) != len(self.times):
            raise ValueError(f"a music script needs one target time per note; got {len(self.keys)} notes and {len(self.times)} times")
        object.__setattr__(self, "keys", tuple(_note_index(k, self.num_keys) for k in self.keys))
        try:
            times = tuple(float(t) for t in self.times)
        except (TypeError, ValueError):
            raise ValueError(f"target times must be numbers of seconds; got {list(self.times)!r}") from None
        if any(not (t == t and abs(t) != float("inf")) for t in times):
            raise ValueError(f"target times must be finite; got {list(times)}")
        if any(t < 0 for t in times):
            raise ValueError(f"target times must be >= 0 seconds since reset; got {list(times)}")
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"target times must be strictly increasing; got {list(times)}")
        object.__setattr__(self, "times", times)

    @classmethod
    def from_notes(cls, notes: Sequence, times: Sequence, name: str = "", num_keys: int = 7) -> "MusicScript":
        """From note names ("Do" ... "Ti") or key indices, and target times in seconds."""
        if isinstance(notes, str):
            raise ValueError(f"notes must be a sequence of note names or indices, not one string; got {notes!r}")
        return cls(tuple(notes), tuple(times), name, num_keys)

    @classmethod
    def random(cls, num_notes: int, generator: torch.Generator | None = None, start: float = 0.8,
               interval: float = 0.6, num_keys: int = 7) -> "MusicScript":
        """Uniformly random keys at regular times ``start + i * interval`` (training draws a fresh script)."""
        if not isinstance(num_notes, int) or num_notes < 1:
            raise ValueError(f"num_notes must be an int >= 1; got {num_notes!r}")
        if not interval > 0 or not start >= 0:
            raise ValueError(f"start must be >= 0 and interval > 0 seconds; got start={start!r}, interval={interval!r}")
        keys = torch.randint(0, num_keys, (num_notes,), generator=generator).tolist()
        return cls(tuple(keys), tuple(start + i * interval for i in range(num_notes)), "random", num_keys)

    @property
    def names(self) -> tuple:
        return tuple(NOTE_NAMES[k] for k in self.keys)

    def __len__(self) -> int:
        return len(self.keys)

    def check_fits(self, duration: float = MUSIC_EPISODE_STEPS * MUSIC_CONTROL_DT, window: float = DEFAULT_WINDOW) -> "MusicScript":
        """Raise unless every note's window closes before ``duration`` seconds (default: one 6 s episode)."""
        last = self.times[-1] + window
        if last > duration:
            raise ValueError(f"script {self.name!r} ends at {self.times[-1]:.3f} s + window {window} s, "
                             f"past the episode's {duration:.3f} s")
        return self


def _melody_dir():
    return resources.files(__package__).joinpath("melodies")


MELODIES = tuple(sorted(p.name[: -len(".json")] for p in _melody_dir().iterdir() if p.name.endswith(".json")))


def load_melody(name: str) -> MusicScript:
    """A shipped melody by name (:data:`MELODIES`), validated."""
    if name not in MELODIES:
        raise ValueError(f"unknown melody {name!r}; valid: {list(MELODIES)}")
    data = json.loads(_melody_dir().joinpath(f"{name}.json").read_text(encoding="utf-8"))
    return MusicScript.from_notes(data["notes"], data["times"], name)


# ------------------------------------------------------------------ key positions
def key_centres(key_boxes) -> torch.Tensor:
    """(K, 3) centres of key boxes given as (x0, y0, z0, x1, y1, z1) rows, left to right."""
    boxes = torch.as_tensor(key_boxes, dtype=torch.float32)
    if boxes.dim() != 2 or boxes.shape[-1] != 6 or boxes.shape[0] == 0:
        raise ValueError(f"key_boxes must be (K, 6) rows (x0, y0, z0, x1, y1, z1), K >= 1; got shape {tuple(boxes.shape)}")
    return 0.5 * (boxes[:, 0:3] + boxes[:, 3:6])


def default_key_centres(resolution: int = 80, **config) -> torch.Tensor:
    """(7, 3) key centres of the 3D simulator with keys (``MPM3DConfig(resolution, keys=True, **config)``).

    The walls sit 1.5 cells inside the domain, so the centres move by a few
    millimetres with the resolution; an env should pass its own simulator's.
    """
    from torchrl_fluid.sim import MPM3DConfig  # the only sim name used; imported on call

    cfg = MPM3DConfig(resolution=resolution, keys=True, **config)
    return key_centres(cfg.key_boxes)


def _key_x(key_x) -> torch.Tensor:
    kx = torch.as_tensor(key_x, dtype=torch.float32)
    if kx.dim() == 2 and kx.shape[-1] == 3:
        kx = kx[:, 0]
    if kx.dim() != 1 or kx.numel() == 0:
        raise ValueError(f"key positions must be (K,) x centres or (K, 3) centres; got shape {tuple(kx.shape)}")
    return kx


# ------------------------------------------------------------------ target ball
def select_target_ball(balls: torch.Tensor, ball_mask: torch.Tensor, note_x: torch.Tensor,
                       neighbourhood: float = DEFAULT_NEIGHBOURHOOD,
                       lookahead: float = DEFAULT_LOOKAHEAD_STEPS * MUSIC_CONTROL_DT) -> torch.Tensor:
    """(B,) int64 slot of the ball that should play the next note (-1 where no ball is present).

    Positions are predicted ``lookahead`` seconds ahead, p = x + lookahead * v.
    Balls with |p_x - note_x| <= ``neighbourhood``: the lowest (smallest
    p_y) wins; none: the ball of smallest |p_x - note_x|. Ties go to the lower slot.

    Args:
        balls: (B, N, 13) rows (x, y, z, quaternion, vx, vy, vz, angular velocity).
        ball_mask: (B, N) bool.
        note_x: (B,) or (B, 1) x of the next note's key.
    """
    if not neighbourhood >= 0 or not lookahead >= 0:
        raise ValueError(f"neighbourhood and lookahead must be >= 0; got {neighbourhood!r}, {lookahead!r}")
    mask = ball_mask.bool()
    pred = balls[..., 0:3] + lookahead * balls[..., 7:10]
    dx = (pred[..., 0] - note_x.reshape(-1, 1).to(pred.dtype)).abs()
    inf = torch.full_like(dx, float("inf"))
    near = mask & (dx <= neighbourhood)
    lowest = torch.where(near, pred[..., 1], inf).argmin(-1)
    nearest = torch.where(mask, dx, inf).argmin(-1)
    out = torch.where(near.any(-1), lowest, nearest)
    return torch.where(mask.any(-1), out, torch.full_like(out, -1))


# ------------------------------------------------------------------ note outcomes
def note_outcome(note_key: torch.Tensor, note_time: torch.Tensor, target_ball: torch.Tensor,
                 key_hits: torch.Tensor, key_hit_time: torch.Tensor, time: torch.Tensor,
                 window: float = DEFAULT_WINDOW) -> torch.Tensor:
    """(B,) int64 outcome of the current note after a control step: PENDING, RIGHT, WRONG or MISSED.

    RIGHT / WRONG: the target ball's first key hit of the step lies in
    [t* - window, t* + window] and is on the note's key / another key.
    MISSED: no such hit and the step ended after t* + window. PENDING
    otherwise (also for scenes with no note, ``note_key`` -1). An early hit
    leaves the note PENDING.

    Args:
        note_key, note_time, target_ball: (B,) or (B, 1).
        key_hits, key_hit_time: (B, K, N) of the step; time: (B,) or (B, 1), the time at its end.
    """
    B = key_hits.shape[0]
    key = note_key.reshape(B).long()
    t_star = note_time.reshape(B).to(torch.float32)
    tb = target_ball.reshape(B).long()
    active = (key >= 0) & (tb >= 0)
    rows = torch.arange(B, device=key_hits.device)
    hits = key_hits[rows, :, tb.clamp(min=0)] > 0  # (B, K)
    times = key_hit_time[rows, :, tb.clamp(min=0)].to(torch.float32)
    first = torch.where(hits, times, torch.full_like(times, float("inf")))
    t_hit, k_hit = first.min(-1)
    in_window = active & hits.any(-1) & ((t_hit - t_star).abs() <= window)
    out = torch.full((B,), PENDING, dtype=torch.long, device=key_hits.device)
    out = torch.where(in_window & (k_hit == key), torch.full_like(out, RIGHT), out)
    out = torch.where(in_window & (k_hit != key), torch.full_like(out, WRONG), out)
    closed = active & ~in_window & (time.reshape(B).to(torch.float32) > t_star + window)
    return torch.where(closed, torch.full_like(out, MISSED), out)


# ------------------------------------------------------------------ batched progress
class MusicPlayer:
    """B scenes' progress through their scripts: the task entries, advancing, the correct-hit rate.

    Use: ``reset(scripts, balls, ball_mask)`` at an episode's start;
    ``task()`` gives the entries of the note in force; after each control
    step compute the reward under that task, then ``step(next_td)`` advances
    the scripts (and re-chooses the target ball of a new note); ``hit_rate()``
    is the metric.

    Args:
        batch_size: B.
        key_x: (K,) x of the key centres, or (K, 3) centres (e.g. :func:`default_key_centres`).
        window: dt of the timing window (s). neighbourhood, lookahead_steps,
            control_dt: the target-ball rule (:func:`select_target_ball`).
        reselect_every_step: re-choose the target ball every step instead
            of once per note.
    """

    def __init__(self, batch_size: int, key_x, *, window: float = DEFAULT_WINDOW,
                 neighbourhood: float = DEFAULT_NEIGHBOURHOOD, lookahead_steps: int = DEFAULT_LOOKAHEAD_STEPS,
                 control_dt: float = MUSIC_CONTROL_DT, reselect_every_step: bool = False):
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an int >= 1; got {batch_size!r}")
        if not window > 0:
            raise ValueError(f"window must be > 0 seconds; got {window!r}")
        if not isinstance(lookahead_steps, int) or lookahead_steps < 0:
            raise ValueError(f"lookahead_steps must be an int >= 0 (paper: 5); got {lookahead_steps!r}")
        self.batch_size = batch_size
        self.key_x = _key_x(key_x)
        self.window, self.neighbourhood = float(window), float(neighbourhood)
        self.lookahead = lookahead_steps * float(control_dt)
        self.reselect_every_step = reselect_every_step
        B = batch_size
        self.keys = torch.full((B, 1), -1, dtype=torch.long)
        self.times = torch.zeros(B, 1)
        self.lengths = torch.zeros(B, dtype=torch.long)
        self.next_index = torch.zeros(B, dtype=torch.long)
        self.target_ball = torch.full((B,), -1, dtype=torch.long)
        self.correct = torch.zeros(B, dtype=torch.long)

    def _pad_to(self, length: int) -> None:
        extra = length - self.keys.shape[1]
        if extra > 0:
            B = self.batch_size
            self.keys = torch.cat([self.keys, torch.full((B, extra), -1, dtype=torch.long)], 1)
            self.times = torch.cat([self.times, torch.zeros(B, extra)], 1)

    def reset(self, scripts, balls: torch.Tensor, ball_mask: torch.Tensor, env_ids=None) -> None:
        """Start ``scripts`` (one, or one per reset scene) in the scenes ``env_ids`` (default: all)."""
        ids = torch.arange(self.batch_size) if env_ids is None else torch.as_tensor(env_ids, dtype=torch.long).reshape(-1)
        if isinstance(scripts, MusicScript):
            scripts = [scripts] * len(ids)
        scripts = list(scripts)
        if len(scripts) != len(ids) or not all(isinstance(s, MusicScript) for s in scripts):
            raise ValueError(f"reset needs one MusicScript or one per reset scene ({len(ids)}); got {len(scripts)} items")
        K = self.key_x.numel()
        for s in scripts:
            if max(s.keys) >= K:
                raise ValueError(f"script {s.name!r} uses key {max(s.keys)} but the scene has {K} keys")
        self._pad_to(max(len(s) for s in scripts))
        for i, s in zip(ids.tolist(), scripts):
            n = len(s)
            self.keys[i] = -1
            self.times[i] = 0.0
            self.keys[i, :n] = torch.tensor(s.keys)
            self.times[i, :n] = torch.tensor(s.times)
            self.lengths[i] = n
        self.next_index[ids] = 0
        self.correct[ids] = 0
        self._select(balls, ball_mask, ids)

    def _current(self) -> tuple[torch.Tensor, torch.Tensor]:
        idx = self.next_index.clamp(max=self.keys.shape[1] - 1).unsqueeze(-1)
        done = self.next_index >= self.lengths
        key = torch.where(done, torch.full_like(self.lengths, -1), self.keys.gather(1, idx).squeeze(-1))
        t = torch.where(done, torch.zeros(self.batch_size), self.times.gather(1, idx).squeeze(-1))
        return key, t

    def _select(self, balls: torch.Tensor, ball_mask: torch.Tensor, ids: torch.Tensor) -> None:
        key, _ = self._current()
        note_x = self.key_x[key.clamp(min=0)]
        chosen = select_target_ball(balls, ball_mask, note_x, self.neighbourhood, self.lookahead)
        chosen = torch.where(key >= 0, chosen, torch.full_like(chosen, -1))
        self.target_ball[ids] = chosen[ids]

    def task(self) -> dict:
        """The task entries of the note in force, each (B, 1)."""
        key, t = self._current()
        note_x = torch.where(key >= 0, self.key_x[key.clamp(min=0)], torch.zeros(self.batch_size))
        return {"note_key": key.unsqueeze(-1), "note_time": t.unsqueeze(-1), "note_x": note_x.unsqueeze(-1),
                "target_ball": self.target_ball.clone().unsqueeze(-1)}

    def step(self, td) -> torch.Tensor:
        """Advance after a control step from its post-step entries ("balls", "ball_mask", "key_hits",
        "key_hit_time", "time"); returns the (B,) outcome of the note that was in force."""
        key, t_star = self._current()
        outcome = note_outcome(key, t_star, self.target_ball, td.get("key_hits"), td.get("key_hit_time"),
                               td.get("time"), self.window)
        self.correct += (outcome == RIGHT).long()
        advanced = outcome != PENDING
        self.next_index = self.next_index + advanced.long()
        ids = torch.arange(self.batch_size) if self.reselect_every_step else advanced.nonzero().reshape(-1)
        if ids.numel():
            self._select(td.get("balls"), td.get("ball_mask"), ids)
        return outcome

    def finished(self) -> torch.Tensor:
        """(B,) bool: every note of the script is consumed."""
        return self.next_index >= self.lengths

    def hit_rate(self) -> torch.Tensor:
        """(B,) float: notes played right inside their window, over the script's notes."""
        return self.correct.float() / self.lengths.clamp(min=1).float()
