"""History windows: sizes of SPEC §2, padding, successors."""

import pytest

from agents.history import build_history_index, history_index, window_of


def test_the_index_is_built_once_per_history_length():
    assert history_index(3) is history_index(3)
    assert history_index(3).sizes == build_history_index(3).sizes


def test_whole_path_sizes_match_the_spec():
    # SPEC §2: 259 x 259 x 3 per objective at t = 4 for n = 5.
    assert build_history_index(5).sizes == (5, 13, 35, 95, 259)


@pytest.mark.parametrize(("n", "sizes"), [(1, (5, 13, 13, 13, 13)), (2, (5, 13, 35, 35, 35))])
def test_short_histories_keep_only_the_last_n_plus_one_columns(n, sizes):
    assert build_history_index(n).sizes == sizes


def test_young_rounds_are_left_padded_with_the_start_column():
    assert window_of((3,), 2) == (3, 3, 3)
    assert window_of((3, 4), 2) == (3, 3, 4)
    assert window_of((3, 4, 4, 3), 2) == (4, 4, 3)


@pytest.mark.parametrize("n", [1, 5])
def test_every_start_column_has_its_own_first_window(n):
    index = build_history_index(n)
    assert [index.start[c] for c in range(5)] == [index.id_of(0, (c,)) for c in range(5)]
    assert [index.windows[0][index.start[c]] for c in range(5)] == [
        (c,) * (n + 1) for c in range(5)
    ]


def test_successor_follows_the_path():
    index = build_history_index(5)
    path = (0, 1, 1, 2, 3)
    wid = index.start[path[0]]
    for t, column in enumerate(path[1:]):
        wid = index.successor[t][wid, column]
        assert wid == index.id_of(t + 1, path[: t + 2])


def test_unreachable_successors_are_marked_and_the_rest_agree_with_id_of():
    """A successor for a column the window cannot step to is -1, never a valid id in disguise."""
    index = build_history_index(2)
    for t, table in enumerate(index.successor):
        for wid, window in enumerate(index.windows[t]):
            for column in range(5):
                if abs(column - window[-1]) > 1:
                    assert table[wid, column] == -1
                else:
                    nxt = index.windows[t + 1][table[wid, column]]
                    assert nxt == (*window, column)[-3:]


def test_unreachable_paths_are_refused():
    with pytest.raises(ValueError, match=r"^path \(0, 2\) is not reachable under the rules$"):
        build_history_index(5).id_of(1, (0, 2))  # a jump of two columns
    with pytest.raises(ValueError, match=r"^at turn 1 a path holds 2 columns, got 1$"):
        build_history_index(5).id_of(1, (0,))


@pytest.mark.parametrize("n", [0, 6])
def test_history_length_outside_1_to_5_is_refused(n):
    with pytest.raises(ValueError, match=rf"^history length must be 1\.\.5, got {n}$"):
        build_history_index(n)
