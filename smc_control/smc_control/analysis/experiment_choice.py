"""Which experiment of a bag to read: the bench's namespace, the reference previews and their origins.

A bag may hold more than one experiment: the topics of several benches (each in its namespace), or experiments
recorded one after another on the same topics, told apart by the origin (``origin_ns``) their ``/reference``
previews carry. :func:`bench_namespace` and :func:`choose_origin` pick one or refuse with
:class:`MixedBagError`. The previews are read without their samples (:func:`read_previews`); the few previews
that give the reference of samples without a controller record are read again whole (:func:`with_values`,
:func:`preview_reference`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smc_control.analysis.recorded_scenario import ScenarioMismatchError
from smc_control.analysis.time_alignment import NS_PER_S
from smc_control.bags import BagError, read_messages
from smc_msgs_py import topics as tp
from smc_msgs_py.preview import Preview, PreviewError, read_preview

__all__ = ["MixedBagError", "bench_namespace", "choose_origin", "preview_reference", "previews_used",
           "read_previews", "with_values"]


class MixedBagError(BagError):
    """A bag that holds more than one experiment (``smc analyze`` exit 2)."""


def bench_namespace(path: Path, present: Mapping[str, Any], namespace: str | None) -> str:
    """The namespace of the bench to read: ``namespace`` if given (checked), else the only one in the bag."""
    found = tp.bench_namespaces(present)
    if namespace is not None:
        try:
            ns = tp.check_namespace(namespace)
        except ValueError as err:
            raise BagError(str(err)) from None
        if found and ns not in found:
            raise BagError(f"bag {path}: no bench in namespace {ns}; the bag holds {', '.join(found)}")
        return ns
    if len(found) > 1:
        raise MixedBagError(f"bag {path}: holds the topics of {len(found)} benches (namespaces {', '.join(found)}); "
                            "choose one with --namespace")
    return found[0] if found else "/"


def read_previews(path: Path, topic: str = tp.REFERENCE) -> list[Preview]:
    """Every decodable ``/reference`` preview, by increasing ``t_first_s``, WITHOUT its samples (a
    :class:`_Header`: ``values`` empty, ``message`` its index in the topic, for :func:`with_values`): a 10-minute
    run has some 17 000 previews of 1000 values, and only the few samples without a controller record need any."""
    previews: list[Preview] = []
    for i, (_, msg) in enumerate(read_messages(path, topic)):
        try:
            p = read_preview(msg)
        except PreviewError:
            continue
        previews.append(_Header(p.origin_ns, p.t_first_s, p.dt_s, p.n_samples, p.n_joints, p.n_derivatives, (), i))
    previews.sort(key=lambda p: p.t_first_s)
    return previews


@dataclass(frozen=True)
class _Header(Preview):
    """A preview without its samples, and which message of its topic it is."""

    message: int = -1


def with_values(path: Path, topic: str, previews: Sequence[Preview], wanted: Sequence[int]) -> list[Preview]:
    """``previews`` with the samples of those at positions ``wanted`` read again from the bag (the others as
    they are)."""
    by_message = {p.message: k for k in wanted if isinstance(p := previews[k], _Header)}
    out = list(previews)
    if not by_message:
        return out
    last = max(by_message)
    for i, (_, msg) in enumerate(read_messages(path, topic)):
        if i in by_message:
            out[by_message[i]] = read_preview(msg)
        if i >= last:
            break
    return out


def previews_used(previews: Sequence[Preview], t_s: NDArray[np.float64]) -> list[int]:
    """The positions in ``previews`` that :func:`preview_reference` reads at times ``t_s``."""
    if not previews:
        return []
    firsts = np.array([p.t_first_s for p in previews])
    i = np.searchsorted(firsts, t_s + 1e-9, side="right") - 1
    return sorted(int(k) for k in np.unique(i[i >= 0]))


def preview_reference(previews: Sequence[Preview], t_s: NDArray[np.float64], n_joints: int) -> NDArray[np.float64]:
    """Reference (rad) of ``n_joints`` joints at experiment times ``t_s`` from the latest preview that
    starts at or before each time and covers it; NaN where none does."""
    out = np.full((t_s.size, n_joints), np.nan)
    if not previews:
        return out
    firsts = np.array([p.t_first_s for p in previews])
    for k, tk in enumerate(t_s):
        i = int(np.searchsorted(firsts, tk + 1e-9, side="right")) - 1
        if i < 0:
            continue
        p = previews[i]
        if p.covers(float(tk)) and p.n_joints >= n_joints:
            ref, _ = p.at(float(tk))
            out[k] = [r[0] for r in ref[:n_joints]]
    return out


def _origin_spans(previews: Sequence[Preview]) -> dict[int, tuple[int, int]]:
    """Per experiment origin, the stamps (ns) its previews cover: from the first preview's first sample to one
    sample period past the last one's last (the pre-roll included: the first preview comes with the origin's
    setting, before it)."""
    spans: dict[int, tuple[int, int]] = {}
    for p in previews:
        lo = p.origin_ns + round(p.t_first_s * NS_PER_S)
        hi = p.origin_ns + round((p.t_last_s + p.dt_s) * NS_PER_S)
        old = spans.get(p.origin_ns, (lo, hi))
        spans[p.origin_ns] = (min(old[0], lo), max(old[1], hi))
    return spans


def choose_origin(path: Path, topic: str, previews: Sequence[Preview],
                  origin: int | None) -> tuple[list[Preview], tuple[int, int] | None]:
    """The previews of the experiment to read and the stamps (ns) its samples lie in (None: the whole bag).

    A bag of one origin is read whole (``origin``, if given, must be that one). Of several, ``origin`` chooses one
    (:class:`MixedBagError` without it, naming the choices), provided no other experiment's previews cover the
    same times: two experiments that ran at once on the same topics cannot be told apart."""
    spans = _origin_spans(previews)
    if origin is not None and spans and origin not in spans:
        raise ScenarioMismatchError(f"--origin {origin}: bag {path} has no experiment of that origin; {topic} holds "
                                    f"{_origin_choices(spans)}")
    if len(spans) <= 1:
        return list(previews), None
    overlaps = [(a, b) for a in spans for b in spans
                if a < b and spans[a][0] < spans[b][1] and spans[b][0] < spans[a][1]]
    if origin is None or any(origin in pair for pair in overlaps):
        if overlaps:
            a, b = next(pair for pair in overlaps if origin in pair) if origin is not None else overlaps[0]
            raise MixedBagError(f"bag {path}: {topic} holds {len(spans)} experiment origins, and those of {a} and {b} "
                                "ns ran at the same time: their samples cannot be told apart; record each bench in its "
                                "own namespace or domain")
        raise MixedBagError(f"bag {path}: {topic} holds {len(spans)} experiment origins ({_origin_choices(spans)}): "
                            "several experiments were recorded one after another; choose one with --origin ORIGIN_NS")
    return [p for p in previews if p.origin_ns == origin], spans[origin]


def _origin_choices(spans: Mapping[int, tuple[int, int]]) -> str:
    """``<origin> ns (a s long), ...`` for a message: what ``--origin`` accepts."""
    return ", ".join(f"{o} ns ({(hi - lo) / NS_PER_S:.3g} s of previews)" for o, (lo, hi) in sorted(spans.items()))
