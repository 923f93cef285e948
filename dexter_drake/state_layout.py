"""Fixed layouts of numeric state vectors: named blocks of fixed shape, in order.

A learner's Drake discrete state is one float vector per group. Its layout
names each block (a scalar, a vector or a row-major matrix) and where it lies,
so that packing, unpacking, logging (the columns of a `VectorLogSink` on the
learner's state output port) and the documentation read one definition.
`StateLayout.namedview` gives pydrake's `namedview` over the same vector, one
field per element ("scatter_0_1" is element (0, 1) of block "scatter").

Integers (counts, indices, flags) are stored as floats; they are exact up to
2^53. Optional values are a 0/1 flag block beside the value block, so that no
NaN ever enters a state vector.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np
from pydrake.common.containers import namedview as _namedview


class StateLayout:
    """Named blocks of fixed shape laid end to end in one float vector.

    Args:
        name: what the vector holds (e.g. "AffordanceModel"); names the namedview.
        blocks: (block name, shape) pairs in vector order; shape () is a scalar.
    """

    def __init__(self, name: str, blocks: Iterable[tuple[str, tuple[int, ...]]]):
        self.name = name
        self.blocks: tuple[tuple[str, tuple[int, ...]], ...] = tuple(
            (str(b), tuple(int(d) for d in shape)) for b, shape in blocks)
        self._slices: dict[str, slice] = {}
        offset = 0
        for block, shape in self.blocks:
            if block in self._slices:
                raise ValueError(f"{name}: block {block!r} declared twice")
            size = math.prod(shape)
            self._slices[block] = slice(offset, offset + size)
            offset += size
        self.size = offset
        self._shapes = dict(self.blocks)

    def __contains__(self, block: str) -> bool:
        return block in self._slices

    def slice(self, block: str) -> slice:
        """Where `block` lies in the vector."""
        return self._slices[block]

    def shape(self, block: str) -> tuple[int, ...]:
        return self._shapes[block]

    def zeros(self) -> np.ndarray:
        return np.zeros(self.size)

    def get(self, vector, block: str) -> np.ndarray:
        """`block` of `vector` in its shape (a view when `vector` is an ndarray)."""
        return np.asarray(vector)[self._slices[block]].reshape(self._shapes[block])

    def scalar(self, vector, block: str) -> float:
        """A scalar block as a Python float."""
        return float(np.asarray(vector)[self._slices[block].start])

    def set(self, vector: np.ndarray, block: str, value) -> None:
        """Writes `value` (a scalar fills the block) into `vector` in place."""
        where = self._slices[block]
        if not self._shapes[block]:
            vector[where.start] = value
        elif np.ndim(value) == 0:
            vector[where] = value
        else:
            vector[where] = np.asarray(value, dtype=float).reshape(-1)

    def offset(self, block: str) -> int:
        """Index of a block's first element (of a scalar block: the element)."""
        return self._slices[block].start

    def pack(self, values: Mapping[str, object]) -> np.ndarray:
        """A new vector from every block's value; KeyError names a missing block."""
        out = self.zeros()
        for block, _ in self.blocks:
            if block not in values:
                raise KeyError(f"{self.name}: no value for block {block!r}")
            self.set(out, block, values[block])
        return out

    def check(self, vector) -> np.ndarray:
        """`vector` as a float array; ValueError unless it has this layout's size."""
        v = np.asarray(vector, dtype=float).reshape(-1)
        if v.shape[0] != self.size:
            raise ValueError(f"{self.name}: expected a state vector of {self.size}, got {v.shape[0]}")
        return v

    def element_names(self) -> tuple[str, ...]:
        """One name per element, in vector order: "count", "mean_2", "scatter_0_1"."""
        names = []
        for block, shape in self.blocks:
            if not shape:
                names.append(block)
                continue
            for index in np.ndindex(*shape):
                names.append("_".join([block, *map(str, index)]))
        return tuple(names)

    def namedview(self):
        """pydrake's namedview class over this layout (one field per element)."""
        return _namedview(self.name, self.element_names())

    def describe(self) -> str:
        """The layout as text, one block a line: "name shape [start:stop]"."""
        return "\n".join(f"{b} {s or 'scalar'} [{self._slices[b].start}:{self._slices[b].stop}]"
                         for b, s in self.blocks)


def pack_rows(layout: StateLayout, vector: np.ndarray, block: str, rows: Mapping[int, np.ndarray]) -> None:
    """Writes sparse rows (row index -> row) into `block` and its presence flags `block_row`."""
    table = layout.get(vector, block)
    present = layout.get(vector, f"{block}_row")
    table[...] = 0.0
    present[...] = 0.0
    for i, row in rows.items():
        table[i] = row
        present[i] = 1.0


def unpack_rows(layout: StateLayout, vector, block: str) -> dict[int, np.ndarray]:
    """The present rows of `block` (row index -> a copy of the row), in index order."""
    table = layout.get(vector, block)
    present = layout.get(vector, f"{block}_row")
    return {int(i): np.array(table[i], dtype=float) for i in np.flatnonzero(present > 0.5)}


def row_blocks(block: str, rows: int, columns: int) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """The blocks of a sparse table: presence flags `block_row` (rows) and `block` (rows, columns)."""
    return ((f"{block}_row", (rows,)), (block, (rows, columns)))
