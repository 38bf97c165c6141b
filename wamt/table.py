"""Keyed tables: state kept from merge to merge per person or per (cell, user), as aligned arrays.

A table holds sorted int64 keys and, for each named column, an array whose first axis runs along the
keys, so that a merge reads and writes the state of all its people in a few array operations instead of
a Python loop over them.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["CellCodes", "KeyedTable", "pair_keys"]


def pair_keys(codes: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """One int64 key per (small code, 32-bit id) pair, e.g. (cell number, the cell's user id)."""
    return (np.asarray(codes, dtype=np.int64) << 32) | (np.asarray(ids, dtype=np.int64) & 0xFFFFFFFF)


class CellCodes:
    """A small int64 code per cell name, the same from merge to merge (for :func:`pair_keys`)."""

    def __init__(self) -> None:
        self._codes: dict[str, int] = {}
        # The last merge's cells and their codes: the same cells mostly merge round after round.
        self._last: tuple[tuple[str, ...], np.ndarray] | None = None

    def __call__(self, cells: tuple[str, ...]) -> np.ndarray:
        """(len(cells),) int64 the code of each cell."""
        if self._last is None or self._last[0] != cells:
            codes = [self._codes.setdefault(c, len(self._codes)) for c in cells]
            self._last = (cells, np.array(codes, dtype=np.int64))
        return self._last[1]


class KeyedTable:
    """Rows of ``columns`` kept sorted by key; ``defaults`` give a new row's value of each column."""

    def __init__(self, defaults: Mapping[str, np.ndarray | float | bool | int]):
        self._defaults = {name: np.asarray(value) for name, value in defaults.items()}
        self.keys = np.zeros(0, dtype=np.int64)
        self.columns: dict[str, np.ndarray] = {
            name: np.zeros((0, *value.shape), dtype=value.dtype) for name, value in self._defaults.items()
        }
        # The keys find() and rows() were last asked for and their answers, while no row has moved: a merge
        # mostly asks for the same keys as the one before.
        # The keys are kept as their bytes: comparing those costs a fifth of comparing arrays.
        self._found: tuple[tuple[int, ...], bytes, np.ndarray] | None = None
        self._asked: tuple[tuple[int, ...], bytes, np.ndarray] | None = None

    def __len__(self) -> int:
        return int(self.keys.size)

    def find(self, keys: np.ndarray) -> np.ndarray:
        """The row of each key, -1 where the table has none."""
        keys = np.asarray(keys, dtype=np.int64)
        cached = _remembered(self._found, keys)
        if cached is not None:
            return cached.copy()
        if self.keys.size == 0:
            rows = np.full(keys.shape, -1, dtype=np.intp)
        else:
            # Clipped, a key past the last one lands on the last row, which is not it.
            rows = np.minimum(np.searchsorted(self.keys, keys), self.keys.size - 1)
            rows = np.where(self.keys[rows] == keys, rows, -1)
        self._found = (keys.shape, keys.tobytes(), rows.copy())
        return rows

    def rows(self, keys: np.ndarray) -> np.ndarray:
        """The row of each key, adding rows with the default values for keys not yet in the table."""
        keys = np.asarray(keys, dtype=np.int64)
        cached = _remembered(self._asked, keys)
        if cached is not None:
            return cached.copy()
        rows = self.find(keys)
        missing = rows < 0
        if missing.any():
            self._insert(np.unique(keys[missing]))
            rows = self.find(keys)
        self._asked = (keys.shape, keys.tobytes(), rows.copy())
        return rows

    def keep(self, mask: np.ndarray) -> None:
        """Drop the rows where ``mask`` is False."""
        if mask.all():
            return
        self._found = self._asked = None
        self.keys = self.keys[mask]
        self.columns = {name: column[mask] for name, column in self.columns.items()}

    def _insert(self, new_keys: np.ndarray) -> None:
        self._found = self._asked = None
        keys = np.concatenate((self.keys, new_keys))
        order = np.argsort(keys, kind="stable")
        self.keys = keys[order]
        for name, column in self.columns.items():
            default = self._defaults[name]
            fresh = np.broadcast_to(default, (new_keys.size, *default.shape))
            self.columns[name] = np.concatenate((column, fresh))[order]


def _remembered(asked: tuple[tuple[int, ...], bytes, np.ndarray] | None, keys: np.ndarray) -> np.ndarray | None:
    """The rows answered last time, if ``keys`` are the keys asked for then."""
    if asked is not None and asked[0] == keys.shape and asked[1] == keys.tobytes():
        return asked[2]
    return None
