"""Keyed tables: rows found, added with defaults, kept sorted and dropped; cell codes."""

from __future__ import annotations

import numpy as np

from wamt.table import CellCodes, KeyedTable, pair_keys


def test_rows_are_added_with_defaults_and_found_again_in_key_order():
    table = KeyedTable({"score": 0.5, "where": np.full(3, np.nan)})
    rows = table.rows(np.array([9, 3, 9]))
    assert table.keys.tolist() == [3, 9] and rows.tolist() == [1, 0, 1]
    table.columns["score"][rows[0]] = 2.0
    rows = table.rows(np.array([5, 9]))
    assert table.keys.tolist() == [3, 5, 9] and rows.tolist() == [1, 2]
    assert table.columns["score"].tolist() == [0.5, 0.5, 2.0]
    assert table.columns["where"].shape == (3, 3) and np.isnan(table.columns["where"]).all()
    assert table.find(np.array([4, 3, 10])).tolist() == [-1, 0, -1]


def test_keep_drops_rows_and_their_columns():
    table = KeyedTable({"seen": 0.0})
    rows = table.rows(np.array([1, 2, 3]))
    table.columns["seen"][rows] = [10.0, 20.0, 30.0]
    table.keep(table.columns["seen"] > 15.0)
    assert table.keys.tolist() == [2, 3] and table.columns["seen"].tolist() == [20.0, 30.0]
    assert len(table) == 2


def test_pair_keys_tell_cells_and_users_apart():
    keys = pair_keys(np.array([0, 0, 1, 1]), np.array([1, 2, 1, 2]))
    assert len(set(keys.tolist())) == 4
    assert pair_keys(np.array([3]), np.array([-1]))[0] != pair_keys(np.array([2]), np.array([-1]))[0]


def test_a_repeated_question_is_answered_again_after_rows_move():
    table = KeyedTable({"seen": 0.0})
    table.rows(np.array([5, 7]))
    asked = np.array([7, 6])
    assert table.find(asked).tolist() == [1, -1]
    assert table.find(asked).tolist() == [1, -1]
    # Adding 6 moves 7 down a row; dropping 5 moves both up: the remembered answers must not outlive that.
    assert table.rows(np.array([6])).tolist() == [1]
    assert table.find(asked).tolist() == [2, 1]
    table.keep(table.keys != 5)
    assert table.find(asked).tolist() == [1, 0] and table.rows(asked).tolist() == [1, 0]
    # An answer is the caller's own: writing into it does not change the next one.
    table.find(asked)[:] = 9
    table.rows(asked)[:] = 9
    assert table.find(asked).tolist() == [1, 0] and table.rows(asked).tolist() == [1, 0]


def test_cell_codes_stay_the_same_whatever_cells_merge_together():
    codes = CellCodes()
    first = codes(("a", "b")).tolist()
    assert codes(("b", "c")).tolist() == [first[1], 2]
    assert codes(("c", "a")).tolist() == [2, first[0]]
