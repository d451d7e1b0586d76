"""Procedural houses: validity (walls, overlaps, support, reachability on the inflated grid), attributes
and relations against the geometry, determinism, batching, capacities and bad configs; the validity and
content checks run on both layouts (lattice, and corridor houses of `HouseConfig.corridor()`), then the
corridor plan's own properties (room counts, corridors, room sizes, doors to the corridor)."""
import functools

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omninav_jax.sim import house_plan
from omninav_jax.sim import house_rules as rules
from omninav_jax.sim import houses
from omninav_jax.sim.house_layout import Layout
from omninav_jax.text import lexicon, vocabulary
from reference import houses as ref

CFG = houses.HouseConfig()
SHAPE = (200, 200)
CFGS = {"lattice": CFG, "corridor": houses.HouseConfig.corridor()}
LAYOUTS = pytest.mark.parametrize("layout", list(CFGS))
SEEDS = st.integers(0, 2**32 - 1)
EXAMPLES = settings(max_examples=30)
EPS = 1e-6


@functools.lru_cache(maxsize=None)
def house(seed, layout="lattice"):
    return houses.generate(seed, CFGS[layout])


@functools.lru_cache(maxsize=None)
def reachable(seed, layout="lattice"):
    """Reference grid (robot_radius inflation) and the cells a BFS reaches from the start."""
    h, _ = house(seed, layout)
    cfg = CFGS[layout]
    free = ~ref.occupancy(h, cfg.world_origin, cfg.cell_size, cfg.grid_shape, cfg.robot_radius)
    start = tuple(np.floor((h.start[:2] - np.asarray(cfg.world_origin)) / cfg.cell_size).astype(int))
    return free, ref.bfs(free, start)


def furniture(h):
    m = h.furn_mask
    return h.furn_lo[m], h.furn_hi[m], h.furn_support[m]


def objects(h):
    m = h.obj_mask
    return h.obj_pos[m] - h.obj_half[m], h.obj_pos[m] + h.obj_half[m], h.obj_support[m]


def boxes_overlap(alo, ahi, blo, bhi):
    return bool(np.all(alo < bhi - EPS) and np.all(blo < ahi - EPS))


# ------------------------------------------------------------------------------------------ validity

@LAYOUTS
@EXAMPLES
@given(SEEDS)
def test_nothing_intersects_a_wall_and_all_fits_the_world(layout, seed):
    cfg = CFGS[layout]
    h, _ = house(seed, layout)
    walls = list(zip(h.wall_lo[h.wall_mask], h.wall_hi[h.wall_mask]))
    assert len(walls) >= 4
    things = list(zip(*furniture(h)[:2])) + list(zip(*objects(h)[:2]))
    assert things
    for lo, hi in things:
        assert not any(boxes_overlap(lo, hi, wl, wh) for wl, wh in walls)
    lo, hi = np.asarray(cfg.world_origin), np.asarray(cfg.world_origin) + np.asarray(cfg.world_extent)
    assert (h.wall_lo[h.wall_mask][:, :2] >= lo).all() and (h.wall_hi[h.wall_mask][:, :2] <= hi).all()
    assert np.allclose(h.wall_hi[h.wall_mask][:, 2], cfg.wall_height)
    assert (h.wall_lo[h.wall_mask][:, 2] == 0).all()


@LAYOUTS
@EXAMPLES
@given(SEEDS)
def test_furniture_footprints_disjoint_and_stacked_pieces_rest_on_their_support(layout, seed):
    h, _ = house(seed, layout)
    lo, hi, sup = furniture(h)
    floor = np.flatnonzero(sup < 0)
    for a in floor:
        assert lo[a, 2] == 0.0
        for b in floor[floor > a]:
            assert not boxes_overlap(lo[a, :2], hi[a, :2], lo[b, :2], hi[b, :2]), (a, b)
    for a in np.flatnonzero(sup >= 0):
        s = sup[a]
        assert sup[s] < 0                                     # one level of stacking (tv on cabinet)
        assert np.isclose(lo[a, 2], hi[s, 2])
        assert (lo[a, :2] >= lo[s, :2] - EPS).all() and (hi[a, :2] <= hi[s, :2] + EPS).all()


@LAYOUTS
@EXAMPLES
@given(SEEDS)
def test_objects_rest_on_their_support_or_the_floor_and_do_not_interpenetrate(layout, seed):
    h, _ = house(seed, layout)
    flo, fhi, _ = furniture(h)
    lo, hi, sup = objects(h)
    assert len(lo) > 0
    for o in range(len(lo)):
        if sup[o] < 0:
            assert np.isclose(lo[o, 2], 0.0, atol=1e-5)
            assert not any(boxes_overlap(lo[o], hi[o], a, b) for a, b in zip(flo, fhi))
        else:
            s = sup[o]
            assert h.furn_mask[s] and rules.FURNITURE[vocabulary.CATEGORIES[h.furn_category[s]]].surface
            assert np.isclose(lo[o, 2], fhi[s, 2], atol=1e-5)       # z = support top + half-height
            assert (lo[o, :2] >= flo[s, :2] - EPS).all() and (hi[o, :2] <= fhi[s, :2] + EPS).all()
        for p in range(o):
            assert not boxes_overlap(lo[o], hi[o], lo[p], hi[p]), (o, p)
    # Pieces standing on a top (objects and stacked furniture) don't overlap each other either.
    slo, shi, ssup = furniture(h)
    for a in np.flatnonzero(ssup >= 0):
        for o in np.flatnonzero(sup == ssup[a]):
            assert not boxes_overlap(slo[a, :2], shi[a, :2], lo[o, :2], hi[o, :2])


@LAYOUTS
@EXAMPLES
@given(SEEDS)
def test_every_room_is_reachable_from_the_start_through_doorways(layout, seed):
    cfg = CFGS[layout]
    h, _ = house(seed, layout)
    free, seen = reachable(seed, layout)
    cx, cy = ref.cell_centres(cfg.world_origin, cfg.cell_size, cfg.grid_shape)
    for r in np.flatnonzero(h.room_mask):
        inside = ((cx > h.room_lo[r, 0]) & (cx < h.room_hi[r, 0])
                  & (cy > h.room_lo[r, 1]) & (cy < h.room_hi[r, 1]))
        assert (inside & seen).any(), f"room {r} unreachable"
    # Reaching a room means crossing walls only at doorways: the reached set never leaves the house,
    # and each doorway's centre cell is reached.
    in_any = np.zeros(cfg.grid_shape, bool)
    for r in np.flatnonzero(h.room_mask):
        in_any |= ((cx > h.room_lo[r, 0] - cfg.wall_thickness) & (cx < h.room_hi[r, 0] + cfg.wall_thickness)
                   & (cy > h.room_lo[r, 1] - cfg.wall_thickness) & (cy < h.room_hi[r, 1] + cfg.wall_thickness))
    assert not (seen & ~in_any).any()
    for c in h.door_center[h.door_mask]:
        ij = tuple(np.floor((c - np.asarray(cfg.world_origin)) / cfg.cell_size).astype(int))
        assert seen[ij]


@LAYOUTS
@EXAMPLES
@given(SEEDS)
def test_doorways_are_wide_open_gaps_and_join_all_rooms(layout, seed):
    cfg = CFGS[layout]
    h, _ = house(seed, layout)
    n = int(h.room_mask.sum())
    assert cfg.min_rooms <= n <= cfg.max_rooms
    walls = list(zip(h.wall_lo[h.wall_mask][:, :2], h.wall_hi[h.wall_mask][:, :2]))
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            a = parent[a]
        return a
    for c, ax, (ra, rb) in zip(h.door_center[h.door_mask], h.door_axis[h.door_mask], h.door_rooms[h.door_mask]):
        half = np.array([cfg.wall_thickness, cfg.door_width / 2 - EPS])
        half = half if ax == 0 else half[::-1]
        assert not any(boxes_overlap(c - half, c + half, a, b) for a, b in walls)
        parent[find(ra)] = find(rb)
    assert len({find(a) for a in range(n)}) == 1


@LAYOUTS
@EXAMPLES
@given(SEEDS)
def test_every_piece_has_a_reachable_approach_cell(layout, seed):
    cfg = CFGS[layout]
    h, _ = house(seed, layout)
    _, seen = reachable(seed, layout)
    cx, cy = ref.cell_centres(cfg.world_origin, cfg.cell_size, cfg.grid_shape)
    for lo, hi, _ in (furniture(h), objects(h)):
        for a, b in zip(lo, hi):
            dx = np.maximum(np.maximum(a[0] - cx, cx - b[0]), 0.0)
            dy = np.maximum(np.maximum(a[1] - cy, cy - b[1]), 0.0)
            assert (seen & (dx * dx + dy * dy <= cfg.approach_dist ** 2)).any()


@LAYOUTS
@EXAMPLES
@given(SEEDS)
def test_start_pose_has_clearance(layout, seed):
    cfg = CFGS[layout]
    h, _ = house(seed, layout)
    lo, hi = ref.footprints(h)
    gaps = [ref.rect_gap(h.start[:2], h.start[:2], a, b) for a, b in zip(lo, hi)]
    assert min(gaps) > cfg.robot_radius
    assert -np.pi <= h.start[2] <= np.pi
    # The sampler gives fresh poses with the same guarantee.
    s = houses.sample_start(h, np.random.default_rng(seed), cfg)
    assert min(ref.rect_gap(s[:2], s[:2], a, b) for a, b in zip(lo, hi)) > cfg.robot_radius
    ij = np.floor((s[:2] - np.asarray(cfg.world_origin)) / cfg.cell_size).astype(int)
    assert reachable(seed, layout)[1][tuple(ij)]


@LAYOUTS
@settings(max_examples=8)
@given(SEEDS, st.sampled_from([0.0, 0.2, 0.35]), st.booleans(), st.booleans())
def test_occupancy_grid_matches_reference(layout, seed, inflate, objs, furn):
    cfg = CFGS[layout]
    h, _ = house(seed, layout)
    got = houses.occupancy_grid(h, cfg.cell_size, cfg.world_origin, cfg.grid_shape, inflate, objs, furn)
    np.testing.assert_array_equal(got, ref.occupancy(h, cfg.world_origin, cfg.cell_size, cfg.grid_shape, inflate, objs,
                                                     furn))
    assert got.any() and not got.all()


# ------------------------------------------------------------------------------------------ content

SEED_LIST = list(range(30))


@LAYOUTS
def test_attributes_match_geometry_and_tables(layout):
    for seed in SEED_LIST[:10]:
        h, d = house(seed, layout)
        for f in np.flatnonzero(h.furn_mask):
            cat = vocabulary.CATEGORIES[h.furn_category[f]]
            kind = rules.FURNITURE[cat]
            assert lexicon.COLOURS[h.furn_colour[f]] in kind.look.colours
            ext = h.furn_hi[f] - h.furn_lo[f]
            shape = lexicon.SHAPES[h.furn_shape[f]]
            fw = sorted(ext[:2])
            assert shape == ("tall" if ext[2] >= 1.5 else "square" if fw[1] / fw[0] <= 1.25 else "rectangular")
            assert lexicon.MATERIALS[h.furn_material[f]] in kind.look.materials
            assert kind.h[0] - EPS <= ext[2] <= kind.h[1] + EPS
            assert d.furniture[f].endswith(cat.replace("_", " "))
        gs = houses.geom_size(h)
        for o in np.flatnonzero(h.obj_mask):
            cat = vocabulary.CATEGORIES[h.obj_category[o]]
            kind = rules.OBJECTS[cat]
            geom, shape = houses.GEOMS[h.obj_geom[o]], lexicon.SHAPES[h.obj_shape[o]]
            assert (geom, shape) in kind.forms
            assert lexicon.MATERIALS[h.obj_material[o]] in kind.look.materials
            assert lexicon.COLOURS[h.obj_colour[o]] in kind.look.colours
            hx, hy, hz = h.obj_half[o]
            if geom in ("sphere", "capsule"):
                assert np.isclose(hx, hy) and hz >= hx - EPS
                assert (gs[o] >= 0).all() and (geom != "capsule" or np.isclose(gs[o, 0] + gs[o, 1], hz))
            assert d.objects[o] == (f"{lexicon.COLOURS[h.obj_colour[o]]} {lexicon.MATERIALS[h.obj_material[o]]} "
                                    f"{cat.replace('_', ' ')}")


@LAYOUTS
def test_colour_table_covers_the_lexicon_and_noisy_colours_stay_nearest_their_word(layout):
    assert set(rules.SRGB) == set(lexicon.COLOURS)
    table = np.array([rules.SRGB[c] for c in lexicon.COLOURS])
    assert ((table >= 0) & (table <= 1)).all()
    for seed in SEED_LIST[:10]:
        h, _ = house(seed, layout)
        for rgb, cid, m in ((h.furn_rgb, h.furn_colour, h.furn_mask), (h.obj_rgb, h.obj_colour, h.obj_mask)):
            rgb, cid = rgb[m], cid[m]
            near = np.argmin(((rgb[:, None] - table[None]) ** 2).sum(-1), 1)
            np.testing.assert_array_equal(near, cid)
            assert np.abs(rgb - table[cid]).max() <= CFG.colour_noise + EPS


def test_rule_tables_use_the_vocabulary_and_lexicon():
    assert set(rules.ROOM_FURNITURE) == set(rules.ROOM_OBJECTS) == set(rules.ROOM_TYPES)
    for name, kind in list(rules.FURNITURE.items()) + list(rules.OBJECTS.items()):
        vocabulary.category_id(name)
        for c in kind.look.colours:
            lexicon.attribute_id("colour", c)
        for m in kind.look.materials:
            lexicon.attribute_id("material", m)
    for name, kind in rules.OBJECTS.items():
        assert all(g in houses.GEOMS and s in lexicon.SHAPES for g, s in kind.forms)
        assert vocabulary.movable_table()[vocabulary.category_id(name)]
    for name in rules.FURNITURE:
        assert not vocabulary.movable_table()[vocabulary.category_id(name)]
    for rtype, places in rules.ROOM_FURNITURE.items():
        seen = set()
        for p in places:
            _, _, refcat = p.where.partition(":")
            assert p.where.split(":")[0] in ("wall", "center", "near", "on")
            assert not refcat or refcat in seen, (rtype, p)          # the reference is placed earlier
            assert 1 <= p.lo <= p.hi and 0 < p.p <= 1
            seen.add(p.category)
        for put in rules.ROOM_OBJECTS[rtype]:
            assert put.category in rules.OBJECTS
            assert all(s == "floor" or rules.FURNITURE[s].surface for s in put.on)


@LAYOUTS
def test_houses_have_same_category_distractors_goal_categories_and_some_out_of_place_objects(layout):
    with_distractors, misplaced, total = 0, 0, 0
    seen_cats = {c: 0 for c in ("chair", "bed", "toilet", "sofa", "tv", "plant", "table", "mug")}
    for seed in SEED_LIST:
        h, _ = house(seed, layout)
        attrs = {}
        for cats, col, mat, m in ((h.furn_category, h.furn_colour, h.furn_material, h.furn_mask),
                                  (h.obj_category, h.obj_colour, h.obj_material, h.obj_mask)):
            for k, c, a in zip(cats[m], col[m], mat[m]):
                attrs.setdefault(int(k), set()).add((int(c), int(a)))
        with_distractors += sum(len(v) >= 2 for v in attrs.values()) >= 3
        present = {vocabulary.CATEGORIES[k] for k in attrs}
        for c in seen_cats:
            seen_cats[c] += c in present
        for o in np.flatnonzero(h.obj_mask):
            rtype = houses.ROOM_TYPES[h.room_type[h.obj_room[o]]]
            cat = vocabulary.CATEGORIES[h.obj_category[o]]
            s = h.obj_support[o]
            where = "floor" if s < 0 else vocabulary.CATEGORIES[h.furn_category[s]]
            total += 1
            misplaced += not any(p.category == cat and where in p.on for p in rules.ROOM_OBJECTS[rtype])
    assert with_distractors >= 0.9 * len(SEED_LIST)
    assert all(n >= 0.7 * len(SEED_LIST) for n in seen_cats.values()), seen_cats
    assert 0.03 <= misplaced / total <= 0.25, misplaced / total


@LAYOUTS
def test_relations_follow_the_geometry(layout):
    cfg = CFGS[layout]
    for seed in SEED_LIST[:8]:
        h, d = house(seed, layout)
        F = cfg.max_furniture
        for f in range(F):
            for g in range(F):
                want = (h.furn_mask[f] and h.furn_mask[g] and f != g and h.furn_room[f] == h.furn_room[g]
                        and h.furn_support[f] != g and h.furn_support[g] != f
                        and ref.rect_gap(h.furn_lo[f, :2], h.furn_hi[f, :2], h.furn_lo[g, :2], h.furn_hi[g, :2])
                        <= cfg.near_dist)
                assert h.furn_near[f, g] == want
        lo, hi = h.obj_pos - h.obj_half, h.obj_pos + h.obj_half
        for o in range(cfg.max_objects):
            for g in range(F):
                want = (h.obj_mask[o] and h.furn_mask[g] and h.obj_room[o] == h.furn_room[g]
                        and h.obj_support[o] != g
                        and ref.rect_gap(lo[o, :2], hi[o, :2], h.furn_lo[g, :2], h.furn_hi[g, :2])
                        <= cfg.near_dist)
                assert h.obj_near[o, g] == want
        on = {(s, t) for s, p, t in d.relations if p == "on"}
        near = {(s, t) for s, p, t in d.relations if p == "near"}
        assert on == ({(f"o{o}", f"f{h.obj_support[o]}") for o in np.flatnonzero(h.obj_mask & (h.obj_support >= 0))}
                      | {(f"f{f}", f"f{s}") for f, s in enumerate(h.furn_support[h.furn_mask]) if s >= 0})
        assert near == ({(f"f{a}", f"f{b}") for a, b in np.argwhere(h.furn_near)}
                        | {(f"o{a}", f"f{b}") for a, b in np.argwhere(h.obj_near)})
        assert len(d.lines()) == 1 + len(d.rooms) + len(d.relations)
        assert d.room_types == [houses.ROOM_TYPES[t] for t in h.room_type[h.room_mask]]
        assert "living_room" in d.room_types
        if layout == "lattice":     # rooms are 3-5 m lattice cells (interior = cell minus a wall thickness)
            size = h.room_hi[h.room_mask] - h.room_lo[h.room_mask] + CFG.wall_thickness
            assert (size >= CFG.room_size[0] - EPS).all() and (size <= CFG.room_size[1] + EPS).all()


# ------------------------------------------------------------------------------------------ corridor plans

CORR = CFGS["corridor"]
CORR_SEEDS = list(range(48))
HALLWAY = houses.ROOM_TYPES.index(rules.CORRIDOR_ROOM)


def _sides(h):
    """Wall-line sides (short, long) [r, 2] of the used rooms (interior + a wall thickness)."""
    size = h.room_hi[h.room_mask] - h.room_lo[h.room_mask] + CORR.wall_thickness
    return np.sort(size, -1)


def _touching(h, a, b):
    """Length of the wall rooms a and b share (their interiors are a wall thickness apart), 0 if none."""
    lo, hi = h.room_lo, h.room_hi
    for ax in (0, 1):
        gap = max(lo[b, ax] - hi[a, ax], lo[a, ax] - hi[b, ax])
        if np.isclose(gap, CORR.wall_thickness, atol=1e-4):
            return max(0.0, min(hi[a, 1 - ax], hi[b, 1 - ax]) - max(lo[a, 1 - ax], lo[b, 1 - ax]))
    return 0.0


def test_corridor_room_counts_span_the_range_and_every_house_has_1_to_3_corridors():
    counts = []
    for seed in CORR_SEEDS:
        h, d = house(seed, "corridor")
        n = int(h.room_mask.sum())
        corridors = int((h.room_type[h.room_mask] == HALLWAY).sum())
        assert CORR.min_rooms <= n <= CORR.max_rooms and 1 <= corridors <= 3
        assert d.room_types.count(rules.CORRIDOR_ROOM) == corridors and "living_room" in d.room_types
        counts.append(n)
    assert min(counts) == CORR.min_rooms and max(counts) == CORR.max_rooms == 15
    wide = houses.HouseConfig.corridor(min_rooms=16, max_rooms=20)
    assert all(16 <= houses.generate(s, wide)[0].room_mask.sum() <= 20 for s in range(3))


def test_corridors_are_narrow_strips_and_rooms_differ_in_size():
    spans_two = 0
    for seed in CORR_SEEDS:
        h, _ = house(seed, "corridor")
        side = _sides(h)
        hall = h.room_type[h.room_mask] == HALLWAY
        lo, hi = CORR.corridor_width
        assert ((side[hall, 0] >= lo - EPS) & (side[hall, 0] <= hi + EPS)).all()
        assert (side[hall, 1] >= CORR.room_size[0] - EPS).all()
        room = side[~hall]
        assert (room[:, 0] >= CORR.room_size[0] - EPS).all()
        assert (room[:, 1] <= 2 * CORR.room_size[1] + EPS).all()
        assert len(np.unique(np.round(room.prod(-1), 3))) > len(room) // 2      # areas differ
        spans_two += (room[:, 1] > CORR.room_size[1] + EPS).any()
    assert spans_two >= 0.9 * len(CORR_SEEDS)


def test_rooms_beside_a_corridor_have_a_door_to_one_and_corridors_are_joined():
    for seed in CORR_SEEDS:
        h, _ = house(seed, "corridor")
        n = int(h.room_mask.sum())
        hall = np.flatnonzero(h.room_type[:n] == HALLWAY)
        doors = {tuple(sorted(p)) for p in h.door_rooms[h.door_mask].tolist()}
        for r in range(n):
            beside = [c for c in hall if c != r and _touching(h, r, c) > 0]
            if r in hall:
                assert all(tuple(sorted((r, c))) in doors for c in beside), (seed, r)
            elif any(_touching(h, r, c) >= CORR.door_width + 1.2 for c in beside):
                assert any(tuple(sorted((r, c))) in doors for c in beside), (seed, r)


def test_plans_partition_the_lattice_into_n_rooms_of_one_or_two_cells():
    for n in range(house_plan.MIN_ROOMS, house_plan.MAX_ROOMS + 1):
        assert house_plan.shapes(n), n
        for seed in range(16):
            plan = house_plan.draw(np.random.default_rng(seed), CORR, n, 2.2)
            assert len(plan.rects) == n and 1 <= sum(plan.corridor) <= 3
            cells = [(i, j) for i0, j0, i1, j1 in plan.rects for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)]
            assert len(cells) == len(set(cells)) == (len(plan.X) - 1) * (len(plan.Y) - 1)
            for (i0, j0, i1, j1), corr in zip(plan.rects, plan.corridor):
                assert corr or (i1 - i0 + 1) * (j1 - j0 + 1) <= 2
            assert plan.doors and all(d in (True, False) for d in plan.doors.values())
        # The capacities the config asks for hold every layout of n rooms (walls, doorways).
        cfg = houses.HouseConfig.corridor(min_rooms=n, max_rooms=n)
        for seed in range(4):
            lay = Layout(np.random.default_rng(seed), cfg)
            assert len(lay.rooms) == n and len(lay.walls) <= cfg.max_walls and len(lay.doors) <= cfg.max_doors


# ------------------------------------------------------------------------------------------ API

def _equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@settings(max_examples=10)
@given(SEEDS)
def test_same_seed_same_house_and_different_seeds_differ(seed):
    a, da = houses.generate(seed, CFG)
    b, db = houses.generate(seed, CFG)
    assert _equal(a, b) and da == db
    c, _ = houses.generate(seed + 1, CFG)
    assert not _equal(a, c)


def test_batch_equals_stacked_single_houses_and_shapes_follow_the_config():
    seeds = [3, 11, 2**31 + 5]
    hb, descs = houses.generate_batch(seeds, CFG)
    for k, s in enumerate(seeds):
        h, d = house(s)
        assert _equal(jax.tree.map(lambda x: x[k], hb), h) and descs[k] == d
    W, R, D, F, O = CFG.max_walls, CFG.max_rooms, CFG.max_doors, CFG.max_furniture, CFG.max_objects
    B = len(seeds)
    want = dict(wall_lo=(B, W, 3), wall_mask=(B, W), room_lo=(B, R, 2), room_type=(B, R), door_center=(B, D, 2),
                door_rooms=(B, D, 2), furn_lo=(B, F, 3), furn_near=(B, F, F), furn_colour=(B, F),
                obj_pos=(B, O, 3), obj_half=(B, O, 3), obj_near=(B, O, F), obj_support=(B, O), start=(B, 3),
                overflow=(B,))
    for k, shape in want.items():
        assert getattr(hb, k).shape == shape, k
    assert hb.wall_lo.dtype == np.float32 and hb.obj_category.dtype == np.int32
    # Masks are prefixes (per geom kind for the typed object slots), and padding is inert.
    for m in (hb.wall_mask, hb.room_mask, hb.door_mask, hb.furn_mask):
        n = m.sum(-1, keepdims=True)
        np.testing.assert_array_equal(m, np.arange(m.shape[-1]) < n)
    layout = CFG.object_layout
    assert (hb.obj_geom == layout).all() and len(layout) == O
    np.testing.assert_array_equal(np.bincount(layout, minlength=len(houses.GEOMS)), CFG.object_slots)
    for g in range(len(houses.GEOMS)):
        m = hb.obj_mask[:, layout == g]
        np.testing.assert_array_equal(m, np.arange(m.shape[-1]) < m.sum(-1, keepdims=True))
    assert (hb.obj_category[~hb.obj_mask] == -1).all() and (hb.furn_support[~hb.furn_mask] == -1).all()
    assert (hb.obj_half[~hb.obj_mask] == 0).all()
    with pytest.raises(ValueError, match="at least one seed"):
        houses.generate_batch([], CFG)


@LAYOUTS
def test_overflow_is_rare_flagged_and_never_overruns_a_capacity(layout):
    cfg = CFGS[layout]
    flags = [bool(house(s, layout)[0].overflow) for s in SEED_LIST]
    assert sum(flags) <= 0.05 * len(SEED_LIST)
    for s in SEED_LIST:
        h = house(s, layout)[0]
        used = np.bincount(h.obj_geom[h.obj_mask], minlength=len(houses.GEOMS))
        full = (used == cfg.object_slots).any() or h.furn_mask.sum() == cfg.max_furniture
        assert not h.overflow or full
    # Capacities at the rules' minimum (corridor: 45 furniture, 60 objects for 15 rooms), below what 8 lattice
    # rooms / 14-15 corridor rooms ask for: flagged, filled, never overrun.
    small = {"lattice": houses.HouseConfig(min_rooms=8, max_rooms=8, object_slots=(14, 2, 8, 8), max_furniture=24),
             "corridor": houses.HouseConfig.corridor(min_rooms=14, object_slots=(20, 4, 20, 16), max_furniture=45)}
    small = small[layout]
    F, O = small.max_furniture, small.max_objects
    for seed in range(3):
        h, d = houses.generate(seed, small)
        assert h.obj_pos.shape == (O, 3) and h.furn_lo.shape == (F, 3) and h.furn_near.shape == (F, F)
        used = np.bincount(h.obj_geom[h.obj_mask], minlength=len(houses.GEOMS))
        assert bool(h.overflow) and h.obj_mask.sum() <= O and h.furn_mask.sum() <= F
        assert h.furn_mask.sum() == F if layout == "lattice" else (used == small.object_slots).any()
        assert len(d.objects) == h.obj_mask.sum() and len(d.furniture) == h.furn_mask.sum()
        assert (h.obj_geom == small.object_layout).all()


@pytest.mark.parametrize("kwargs, msg", [
    (dict(min_rooms=6, max_rooms=4), "min_rooms <= max_rooms"),
    (dict(max_rooms=10), "max_rooms <= 9"),
    (dict(max_furniture=8), "max_furniture"),
    (dict(object_slots=(4, 1, 3, 2)), "object_slots"),
    (dict(object_slots=(0, 4, 30, 30)), "no geom kind"),
    (dict(object_slots=(30, 4, 30)), "object_slots must be"),
    (dict(max_walls=20), "max_walls"),
    (dict(max_doors=0), "max_doors"),
    (dict(door_width=0.8), "door_width"),
    (dict(room_size=(3.0, 6.5)), "does not fit"),
    (dict(room_size=(5.0, 3.0)), "room_size"),
    (dict(out_of_place=1.5), "probabilities"),
    (dict(max_rooms=8.0), "positive int"),
])
def test_malformed_config_is_a_clear_error(kwargs, msg):
    with pytest.raises(ValueError, match=msg) as e:
        houses.HouseConfig(**kwargs)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("kwargs, msg", [
    (dict(layout="spiral"), "layout must be one of lattice|corridor"),
    (dict(max_rooms=21), r"3 <= min_rooms <= max_rooms <= 20 for corridor"),
    (dict(min_rooms=2), r"3 <= min_rooms"),
    (dict(min_rooms=12, max_rooms=10), "min_rooms <= max_rooms"),
    (dict(corridor_width=(1.0, 2.0)), "corridor_width"),
    (dict(corridor_width=(2.0, 1.5)), "corridor_width"),
    (dict(world_origin=(-10.0, -10.0), world_extent=(20.0, 20.0)), "do not fit the world box"),
    (dict(max_walls=40), "max_walls = 40 is too small for 15 corridor rooms"),
    (dict(max_doors=12), "max_doors"),
    (dict(max_furniture=40), "max_furniture"),
    (dict(object_slots=(20, 4, 20, 10)), "object_slots"),
])
def test_malformed_corridor_config_is_a_one_line_error(kwargs, msg):
    with pytest.raises(ValueError, match=msg) as e:
        houses.HouseConfig.corridor(**kwargs)
    assert "\n" not in str(e.value)


def test_occupancy_grid_rejects_a_batch():
    hb, _ = houses.generate_batch([1, 2], CFG)
    with pytest.raises(ValueError, match="one house"):
        houses.occupancy_grid(hb)


def test_house_is_a_jax_pytree_that_jit_and_vmap_consume():
    hb, _ = houses.generate_batch([4, 5], CFG)
    per_cat = jax.jit(jax.vmap(lambda h: jax.numpy.zeros(vocabulary.NUM_CATEGORIES, jax.numpy.int32)
                               .at[h.obj_category].add(h.obj_mask.astype(jax.numpy.int32))))(hb)
    for k in range(2):
        want = np.bincount(hb.obj_category[k][hb.obj_mask[k]], minlength=vocabulary.NUM_CATEGORIES)
        np.testing.assert_array_equal(np.asarray(per_cat[k]), want)
