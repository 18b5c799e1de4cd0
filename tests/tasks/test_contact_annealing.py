"""tasks.contact_annealing: the order of the annealing walk's solves
(bisections toward a failed level, at most ``max_bisections`` in a row, at
most ``max_solves`` in all) and the schedule's validation. No solves."""

import dataclasses

import pytest

from vlwip_jax.model.contact import ContactParams
from vlwip_jax.tasks.contact_annealing import AnnealingWalk, ContactAnnealing


def walk_pattern(annealing, outcomes):
    """The levels an :class:`AnnealingWalk` hands out when its solves go as
    ``outcomes`` (a list of bools, consumed in order; then True)."""
    walk, seen, outcomes = AnnealingWalk(annealing), [], list(outcomes)
    while (level := walk.next()) is not None:
        seen.append(level)
        walk.report(outcomes.pop(0) if outcomes else True)
    return walk, seen


def test_the_walk_bisects_toward_a_failed_level_and_caps_its_solves():
    smoothing = ContactParams().smoothing
    base = ContactAnnealing(levels=((0.04, smoothing), (1.0, smoothing)))
    # a failed level is bisected in log scale toward the last accepted one
    walk, seen = walk_pattern(base, [True, False])
    assert seen[2][0] == pytest.approx(0.2) and seen[3][0] == 1.0 and walk.reached_final
    # accepted bisections reset the per-level count, but not the overall cap
    capped = dataclasses.replace(base, max_bisections=3, max_solves=7)
    walk, seen = walk_pattern(capped, [True] + [False, True] * 20)
    assert len(seen) == 7 and walk.solves == 7 and not walk.reached_final
    # a first level that fails ends the walk; so do max_bisections failures in a row
    assert len(walk_pattern(base, [False])[1]) == 1
    walk, seen = walk_pattern(dataclasses.replace(base, max_bisections=2), [True] + [False] * 9)
    assert len(seen) == 4 and not walk.reached_final
    for bad, named in ((dict(max_solves=1), "max_solves"), (dict(max_solves=5.0), "max_solves"),
                       (dict(max_bisections=-1), "max_bisections"),
                       (dict(assist_stiffness=0.0), "assist_stiffness")):
        with pytest.raises(ValueError, match=named):
            dataclasses.replace(base, **bad).validate()


def test_the_default_walk_is_the_virtual_floor_and_ends_without_it():
    steps = ContactAnnealing().validate().steps()
    assert steps[-1] == (1.0, ContactParams().smoothing, float("inf"), 0.0)
    assert all(scale == 1.0 for scale, *_ in steps)  # the real pit throughout
    prices = [p for _, _, p, _ in steps[:-1]]
    stiffness = [k for *_, k in steps[:-1]]
    assert prices == sorted(prices) and stiffness == sorted(stiffness, reverse=True)
    with pytest.raises(ValueError, match="assist_stiffness"):
        ContactAnnealing(levels=((1.0, ContactParams().smoothing, 1.0, 0.0),
                                 (1.0, ContactParams().smoothing))).validate()
    with pytest.raises(ValueError, match="final_violation"):
        ContactAnnealing(final_violation=0.0).validate()


def test_a_failed_first_assisted_level_is_retried_on_a_cheaper_floor():
    smoothing = ContactParams().smoothing
    first = (1.0, smoothing, 0.1, 6000.0)
    floor = ContactAnnealing(levels=(first, (1.0, smoothing, 1.0, 6000.0), (1.0, smoothing)),
                             first_fallback_prices=(0.03, 0.01), first_fallback_stiffness=())
    # the first fails: its floor at 0.03 (cold, nothing accepted yet), then the
    # first level itself, warm, and on
    walk, seen = walk_pattern(floor, [False])
    assert [p for _, _, p, _ in seen] == [0.1, 0.03, 0.1, 1.0, float("inf")]
    assert seen[1][:2] == first[:2] and seen[1][3] == first[3] and walk.reached_final
    # 0.03 fails too: 0.01 replaces it; then nothing cheaper is left and the walk stops
    walk, seen = walk_pattern(floor, [False, False])
    assert [p for _, _, p, _ in seen] == [0.1, 0.03, 0.01, 0.1, 1.0, float("inf")]
    walk, seen = walk_pattern(floor, [False, False, False])
    assert [p for _, _, p, _ in seen] == [0.1, 0.03, 0.01] and not walk.reached_final
    # no fallback prices, or a first level without a floor: a failed first level ends it
    assert len(walk_pattern(dataclasses.replace(floor, first_fallback_prices=()), [False])[1]) == 1
    plain = ContactAnnealing(levels=((0.04, smoothing), (1.0, smoothing)))
    assert len(walk_pattern(plain, [False])[1]) == 1
    # once a level is accepted, failures bisect as before (no easing)
    walk, seen = walk_pattern(floor, [True, False])
    assert seen[2][2] == pytest.approx((0.1 * 1.0) ** 0.5)
    for bad in ((0.01, 0.03), (0.0,), (float("inf"),)):
        with pytest.raises(ValueError, match="first_fallback_prices"):
            dataclasses.replace(floor, first_fallback_prices=bad).validate()


def test_then_on_a_stiffer_floor_at_the_first_levels_own_price():
    smoothing = ContactParams().smoothing
    first = (1.0, smoothing, 0.1, 6000.0)
    floor = ContactAnnealing(levels=(first, (1.0, smoothing, 1.0, 6000.0), (1.0, smoothing)),
                             first_fallback_prices=(0.03,),
                             first_fallback_stiffness=(3000.0, 30000.0, 60000.0))
    # the cheaper floor fails: the stiffer ones (not the softer 3000) at 0.1 in turn;
    # the first accepted, the first level itself next
    walk, seen = walk_pattern(floor, [False, False])
    assert seen[:4] == [first, (1.0, smoothing, 0.03, 6000.0), (1.0, smoothing, 0.1, 30000.0),
                        first] and walk.reached_final
    walk, seen = walk_pattern(floor, [False, False, False])
    assert seen[3] == (1.0, smoothing, 0.1, 60000.0) and seen[4] == first
    walk, seen = walk_pattern(floor, [False] * 4)
    assert len(seen) == 4 and walk.last is None and not walk.reached_final
    assert ContactAnnealing().first_fallback_stiffness  # on by default
    for bad in ((30000.0, 6000.0), (0.0,), (float("inf"),)):
        with pytest.raises(ValueError, match="first_fallback_stiffness"):
            dataclasses.replace(floor, first_fallback_stiffness=bad).validate()
