"""Ray tasks: an argument the calls share is put in the object store once (xt28_policy.parallel.shared_once)."""

from __future__ import annotations

from xt28_policy.parallel import shared_once


def test_an_object_shared_by_several_calls_is_put_once_and_passed_by_its_reference():
    dem = b"\x00" * 100_000  # (a terrain's DEM, inside each spec: only the calls' own arguments are shared by
    # identity, so spec_b, another object, carries its copy; Ray passes a top-level reference as its value)
    actor, spec_a, spec_b = object(), {"terrain": "a", "dem": dem}, {"terrain": "b", "dem": dem}
    args = [(actor, spec_a, [0, 1]), (actor, spec_a, [2, 3]), (actor, spec_b, [4]), (actor, {"x": 1}, [5])]
    put: list = []

    def fake_put(value):
        put.append(value)
        return ("ref", len(put) - 1)

    out = shared_once(args, fake_put)
    assert len(put) == 2 and put[0] is actor and put[1] is spec_a  # each shared object once, in order of use
    assert [call[0] for call in out] == [("ref", 0)] * 4
    assert out[0][1] == out[1][1] == ("ref", 1)
    assert out[2][1] is spec_b and out[3][1] == {"x": 1}  # used by one call only: passed as it is
    assert [call[2] for call in out] == [[0, 1], [2, 3], [4], [5]]


def test_small_values_are_never_put():
    args = [(1, "lesson", None, 2.5), (1, "lesson", None, 2.5)]
    assert shared_once(args, lambda value: (_ for _ in ()).throw(AssertionError(value))) == args
