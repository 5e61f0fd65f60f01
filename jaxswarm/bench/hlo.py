"""Kernels per loop iteration, counted in XLA's optimised HLO (host only).

A compiled program's ``as_text()`` lists its computations. Every instruction of a computation
that runs on its own (not inside a fusion) is one kernel launch, except those that only name
data (``parameter``, ``get-tuple-element``, ``tuple``, ``constant``, ``bitcast``, ...). A
``while`` runs its body and condition once per trip (``known_trip_count`` when XLA knows it, else
counted once, "per iteration"), a ``conditional`` one of its branches (the largest is counted),
a ``call`` its computation. Computations applied inside an instruction (a fusion's body, a
reduction's combiner) are part of that one kernel.

``step_loop_kernels`` answers the question the bench asks: how many kernels one iteration of
the training's step loop (the ``while`` whose trip count XLA cannot know) launches.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from functools import cache

NO_KERNEL = frozenset(
    {"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "after-all", "opt-barrier"}
)
_HEADER = re.compile(r"^(?:ENTRY )?%?([\w.\-]+) \(.*\) -> .* \{$")
_INSTRUCTION = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = .*?\s([a-z][a-z0-9\-]*)\((.*)$")
_TRIP = re.compile(r'"known_trip_count":\{"n":"(\d+)"\}')


def _ref(attrs: str, name: str) -> str | None:
    found = re.search(rf"\b{name}=%?([\w.\-]+)", attrs)
    return found.group(1) if found else None


def _refs(attrs: str, name: str) -> list[str]:
    found = re.search(rf"\b{name}=\{{([^}}]*)\}}", attrs)
    return [] if not found else [r.strip().lstrip("%") for r in found.group(1).split(",")]


@dataclass(frozen=True)
class Instruction:
    name: str
    opcode: str
    attrs: str


@dataclass
class Module:
    computations: dict[str, list[Instruction]] = field(default_factory=dict)
    entry: str = ""


def parse(text: str) -> Module:
    """The computations of an HLO module's text and the name of its entry."""
    module, current = Module(), None
    for line in text.splitlines():
        header = _HEADER.match(line)
        if header:
            current = header.group(1)
            module.computations[current] = []
            if line.startswith("ENTRY"):
                module.entry = current
            continue
        if line.strip() == "}":
            current = None
            continue
        found = _INSTRUCTION.match(line) if current else None
        if found:
            module.computations[current].append(Instruction(*found.groups()))
    if not module.entry:
        raise ValueError("no ENTRY computation in the HLO text")
    return module


def kernels(module: Module, computation: str) -> Counter:
    """Kernel launches of one run of ``computation``, by opcode (``while`` bodies times their
    known trip counts, a ``while`` of unknown trip count once)."""

    @cache
    def count(name: str) -> tuple[tuple[str, int], ...]:
        total: Counter = Counter()
        for ins in module.computations[name]:
            if ins.opcode in NO_KERNEL:
                continue
            if ins.opcode == "while":
                trip = _TRIP.search(ins.attrs)
                times = int(trip.group(1)) if trip else 1
                for part in (_ref(ins.attrs, "body"), _ref(ins.attrs, "condition")):
                    for op, n in count(part):
                        total[op] += times * n
            elif ins.opcode == "conditional":
                branches = _refs(ins.attrs, "branch_computations") or [
                    b
                    for b in (
                        _ref(ins.attrs, "true_computation"),
                        _ref(ins.attrs, "false_computation"),
                    )
                    if b
                ]
                biggest = max((Counter(dict(count(b))) for b in branches), key=lambda c: c.total())
                total.update(biggest)
                total["conditional"] += 1
            elif ins.opcode == "call":
                total.update(dict(count(_ref(ins.attrs, "to_apply"))))
            else:
                total[ins.opcode] += 1
        return tuple(sorted(total.items()))

    return Counter(dict(count(computation)))


def step_loop_kernels(text: str) -> dict:
    """Kernels of one iteration (body and condition) of the largest ``while`` without a known
    trip count: the training's step loop. ``{"kernels": n, "by_opcode": {...}, "loops": m}``,
    ``loops`` being how many such whiles the program has."""
    module = parse(text)
    unknown = [
        ins
        for comp in module.computations.values()
        for ins in comp
        if ins.opcode == "while" and not _TRIP.search(ins.attrs)
    ]
    if not unknown:
        raise ValueError("no while loop of unknown trip count in the program")
    best: Counter = Counter()
    for ins in unknown:
        body = kernels(module, _ref(ins.attrs, "body"))
        body.update(kernels(module, _ref(ins.attrs, "condition")))
        if body.total() > best.total():
            best = body
    return {
        "kernels": best.total(),
        "by_opcode": dict(best.most_common()),
        "loops": len(unknown),
    }
