"""Exact, compact storage of whole trajectories: what a replay buffer's checkpoint holds.

A batch of trajectories ``(n, K)`` repeats most of itself: an observation
``("next", key)`` at step t is ``key`` at step t + 1, and an episode's
simulator parameters, task and trajectory id are the same at every step.
:func:`pack_trajectories` stores each entry in the cheapest of three forms,
chosen by measuring it:

* ``full``: the tensor as it is;
* ``constant``: the first step, broadcast along the trajectory;
* ``shifted`` (``"next"`` entries): the root entry one step later, plus the last step.

A predicted form also stores every step where the prediction is not
bit-identical to the data (a padded trajectory's end, a relabelled reward),
so :func:`unpack_trajectories` restores the batch bit for bit: same values,
NaNs and signed zeros included, same dtypes.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

FORMAT = 1


def _bytes(x: torch.Tensor) -> torch.Tensor:
    """``x`` (n, K, ...) as its raw bytes per step, (n, K, bytes): equal rows are bit-identical steps."""
    n, k = x.shape[:2]
    return x.contiguous().view(torch.uint8).reshape(n, k, -1)


def _exceptions(x: torch.Tensor, predicted: torch.Tensor) -> torch.Tensor:
    """(n, K) bool: the steps where ``predicted`` is not bit-identical to ``x``."""
    return (_bytes(x) != _bytes(predicted)).any(-1)


def _predicted(kind: str, head: torch.Tensor, source: torch.Tensor | None, k: int) -> torch.Tensor:
    if kind == "constant":
        return head.expand(head.shape[0], k, *head.shape[2:])
    return torch.cat([source[:, 1:], head], 1)  # shifted: the root entry one step later, then the last step


def _pack_entry(x: torch.Tensor, source: torch.Tensor | None) -> dict:
    n, k = x.shape[:2]
    step_bytes = x[0, 0].numel() * x.element_size() if x.numel() else 0
    best = {"kind": "full", "data": x.clone()}
    best_cost = x.numel() * x.element_size()
    candidates = [("constant", x[:, :1])]
    if source is not None:
        candidates.append(("shifted", x[:, -1:]))
    for kind, head in candidates:
        wrong = _exceptions(x, _predicted(kind, head, source, k))
        count = int(wrong.sum())
        cost = head.numel() * head.element_size() + (wrong.numel() + count * step_bytes if count else 0)
        if cost < best_cost:
            best_cost = cost
            best = {"kind": kind, "head": head.clone(), "where": wrong if count else None,
                    "values": x[wrong].clone() if count else None}
    return best


def pack_trajectories(td: TensorDictBase) -> dict:
    """A trajectory batch ``(n, K)`` as a dict of the fewest tensors that restore it exactly."""
    if td.batch_dims != 2:
        raise ValueError(f"pack_trajectories takes a (n, K) batch of trajectories; got batch size {tuple(td.batch_size)}")
    keys = [(key,) if isinstance(key, str) else tuple(key) for key in td.keys(True, True)]
    entries = []
    for key in keys:
        x = td.get(key)
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"entry {'/'.join(key)!r} is not a tensor ({type(x).__name__}); only tensors are stored")
        source = None
        if key[0] == "next" and key[1:] in keys:
            root = td.get(key[1:])
            if isinstance(root, torch.Tensor) and root.shape == x.shape and root.dtype == x.dtype:
                source = root
        entry = _pack_entry(x, source)
        if entry["kind"] == "shifted":
            entry["source"] = key[1:]
        entries.append((key, entry))
    return {"format": FORMAT, "batch_size": list(td.batch_size), "entries": entries}


def unpack_trajectories(packed: dict) -> TensorDict:
    """The batch :func:`pack_trajectories` packed, bit for bit."""
    if packed.get("format") != FORMAT:
        raise ValueError(f"packed trajectories of format {packed.get('format')!r}; this version reads format {FORMAT}")
    n, k = packed["batch_size"]
    tensors = {}
    # root entries first: a shifted "next" entry is built from its root entry
    for key, entry in sorted(packed["entries"], key=lambda item: item[1]["kind"] == "shifted"):
        if entry["kind"] == "full":
            x = entry["data"]
        else:
            source = tensors[tuple(entry["source"])] if entry["kind"] == "shifted" else None
            x = _predicted(entry["kind"], entry["head"], source, k).clone()
            if entry["where"] is not None:
                x[entry["where"]] = entry["values"]
        tensors[tuple(key)] = x
    out = TensorDict({}, batch_size=[n, k])
    for key, _ in packed["entries"]:  # in the packed batch's own key order
        out.set(tuple(key), tensors[tuple(key)])
    return out
