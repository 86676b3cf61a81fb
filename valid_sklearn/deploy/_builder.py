"""The one helper every part of the graph is written with: nodes and constants, each output
named once, the cuts and sums a box tensor needs computed once."""

from __future__ import annotations

import numpy as np

__all__ = ["_Builder"]


class _Builder:
    """Nodes and constants of one graph, each output named once (``t0``, ``t1``, ...)."""

    def __init__(self):
        self.nodes, self.constants, self._n, self._memo = [], [], 0, {}

    def _name(self, stem: str = "t") -> str:
        self._n += 1
        return f"{stem}{self._n}"

    def const(self, value, dtype=np.float64) -> str:
        from onnx import numpy_helper

        name = self._name("c")
        self.constants.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def op(self, kind: str, *inputs: str, out: str | None = None, domain: str = "", **attrs):
        from onnx import helper

        name = out or self._name()
        self.nodes.append(helper.make_node(kind, list(inputs), [name], domain=domain, **attrs))
        return name

    def split(self, x: str, parts, axis: int) -> list[str]:
        """``x`` cut along ``axis`` into ``parts`` slices of one (an int) or slices of the
        given widths (a tuple), each cut made once."""
        key = ("split", x, parts, axis)
        if key not in self._memo:
            from onnx import helper

            count = parts if isinstance(parts, int) else len(parts)
            names = [self._name() for _ in range(count)]
            if isinstance(parts, int):
                node = helper.make_node("Split", [x], names, axis=axis, num_outputs=parts)
            else:
                widths = self.const(parts, np.int64)
                node = helper.make_node("Split", [x, widths], names, axis=axis)
            self.nodes.append(node)
            self._memo[key] = names
        return self._memo[key]

    def once(self, key, make) -> str:
        """``make()``, computed once per ``key`` (a box tensor's columns, areas)."""
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    def name(self, x: str, out: str) -> str:
        """``x`` named ``out`` (a graph output): its node's output renamed where no node
        reads ``x`` yet, else an ``Identity`` (``x`` an input or a constant, or read)."""
        node = next((n for n in reversed(self.nodes) if x in n.output), None)
        read = any(x in n.input for n in self.nodes)
        kept = any(x == v or (isinstance(v, (list, tuple)) and x in v)
                   for v in self._memo.values())  # fmt: skip
        if node is None or read or kept:
            return self.op("Identity", x, out=out)
        node.output[list(node.output).index(x)] = out
        return out

    def dims(self, x: str, count: int = 1) -> str:
        """The first ``count`` sizes of ``x`` (its row count by default) as a 1D int64
        tensor (one node, each taken once)."""
        return self.once(("dims", x, count),
                         lambda: self.op("Shape", x, start=0, end=count))  # fmt: skip

    def same_rows(self, x: str, like: str) -> None:
        """``x`` has ``like``'s rows: :meth:`dims` of ``x`` is ``like``'s (one Shape node)."""
        self._memo[("dims", x, 1)] = self.dims(like)

    def col(self, x: str, j: int) -> str:
        """Column ``j`` of a 2D tensor as a vector (one node)."""
        return self.op("Gather", x, self.const(j, np.int64), axis=1)

    def unsqueeze(self, x: str, axis: int) -> str:
        return self.op("Unsqueeze", x, self.const([axis], np.int64))

    def where(self, cond: str, a: str, b: str, out: str | None = None) -> str:
        return self.op("Where", cond, a, b, out=out)
