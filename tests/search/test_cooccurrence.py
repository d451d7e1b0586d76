"""The co-occurrence builder on annotation files the tests write, malformed files, the shipped default
table and the command-line entry point."""
import json

import numpy as np
import pytest

from omninav_jax.search import commonsense, cooccurrence as co, names
from omninav_jax.text import vocabulary
from reference import search_confirm as ref

K = vocabulary.NUM_CATEGORIES
cid = vocabulary.category_id

SMALL = [
    {"image_id": 1, "objects": [{"object_id": 1, "names": ["Coffee Mug"]}, {"names": ["table"]},
                                {"names": ["floor"]}]},
    {"image_id": 2, "objects": [{"names": ["couch"]}, {"names": ["cushions"]}, {"name": "TV"}]},
    {"image_id": 3, "objects": [{"names": ["mug", "cup"]}, {"names": ["dining table"]},
                                {"names": ["chairs"]}]},
    {"image_id": 4, "objects": []},
    {"image_id": 5, "objects": [{"names": ["sofa"]}, {"names": ["wall"]}]},
]


def write(tmp_path, obj, name="objects.json"):
    p = tmp_path / name
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def test_builder_on_small_file(tmp_path):
    t = co.build_file(write(tmp_path, SMALL))
    q = t["q"]
    assert t["images"] == 5 and t["dropped"] == 2                       # floor, wall
    sets = [{cid("mug"), cid("table")}, {cid("sofa"), cid("pillow"), cid("tv")},
            {cid("mug"), cid("cup"), cid("table"), cid("chair")}, set(), {cid("sofa")}]
    np.testing.assert_allclose(q, ref.cooccurrence(sets, K), atol=1e-7)
    assert q[cid("sofa"), cid("tv")] == 0.5 and q[cid("tv"), cid("sofa")] == 1.0
    assert q[cid("mug"), cid("chair")] == 0.5 and q[cid("mug"), cid("mug")] == 1.0
    assert np.all(q[cid("bed")] == 0)                                    # never seen: no evidence
    assert t["count"][cid("mug")] == 2


@pytest.mark.parametrize("name,want", [("coffee mug", "mug"), ("Couch", "sofa"), ("TV", "tv"),
                                        ("tissue box", "tissue_box"), ("tissue-box", "tissue_box"),
                                        ("bookshelves", "shelf"), ("cups", "cup"), ("boxes", "box"),
                                        ("potted plant", "plant"), ("giraffe", None), ("", None)])
def test_name_normalisation(name, want):
    assert names.normalise(name) == want


@pytest.mark.parametrize("content,field", [
    ("{not json", "not valid JSON"),
    ({"images": []}, "top level must be a list"),
    ([{"image_id": 1}], "images[0] must be an object with an 'objects' field"),
    ([{"objects": {"names": ["mug"]}}], "images[0].objects must be a list"),
    ([{"objects": [{"names": ["mug"]}, {"names": "mug"}]}], "images[0].objects[1].names"),
    ([{"objects": [{"names": [3]}]}], "images[0].objects[0].names"),
    ([{"objects": [{"x": 1}]}], "images[0].objects[0] has neither"),
    ([{"objects": [{"name": 5}]}], "images[0].objects[0].name must be a string"),
    ([{"objects": ["mug"]}], "images[0].objects[0] must be an object"),
])
def test_malformed_files_name_file_and_field(tmp_path, content, field):
    p = write(tmp_path, content, "bad.json")
    with pytest.raises(ValueError) as e:
        co.build_file(p)
    assert str(p) in str(e.value) and field in str(e.value)


def test_non_utf8_file(tmp_path):
    p = tmp_path / "bin.json"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ValueError, match="bin.json"):
        co.build_file(p)


def test_default_table_is_reproducible_and_informative():
    shipped = json.loads(co.DEFAULT_ANNOTATIONS.read_text())
    assert shipped == commonsense.generate()                             # the data is its generator's
    q = co.default_table()
    np.testing.assert_array_equal(co.build_file(co.DEFAULT_ANNOTATIONS)["q"], q)
    assert q.shape == (K, K) and q.min() >= 0 and q.max() <= 1
    np.testing.assert_array_equal(np.diag(q), 1.0)                       # every category appears
    assert q[cid("desk"), cid("chair")] > 0.6 and q[cid("bed"), cid("pillow")] > 0.6
    assert q[cid("toilet"), cid("towel")] > q[cid("toilet"), cid("laptop")]
    assert q[cid("mug"), cid("bed")] < 0.05 and q[cid("stove"), cid("counter")] > 0.7
    assert 0 < q[cid("chair"), cid("table")] < 1                         # informative, not certain


def test_main_writes_loadable_table(tmp_path, capsys):
    src = write(tmp_path, SMALL)
    out = tmp_path / "sub" / "table.npz"
    assert co.main(["--annotations", str(src), "--out", str(out)]) == 0
    msg = capsys.readouterr().out
    assert " s" in msg and "5 images" in msg and str(out) in msg
    np.testing.assert_array_equal(co.load(out), co.build_file(src)["q"])
    assert not list(out.parent.glob("*.npz.tmp*")) and len(list(out.parent.iterdir())) == 1


def test_main_reports_bad_input_without_traceback(tmp_path, capsys):
    missing = tmp_path / "missing.json"
    assert co.main(["--annotations", str(missing), "--out", str(tmp_path / "t.npz")]) == 2
    err = capsys.readouterr().err
    assert "missing.json" in err and "cannot read" in err and not (tmp_path / "t.npz").exists()
    bad = write(tmp_path, [{"objects": [{"names": "mug"}]}], "bad.json")
    assert co.main(["--annotations", str(bad)]) == 2
    assert "images[0].objects[0].names" in capsys.readouterr().err


def test_load_rejects_bad_tables(tmp_path):
    p = tmp_path / "t.npz"
    np.savez(p, q=np.zeros((3, 3), np.float32), categories=np.array(["a", "b", "c"]))
    with pytest.raises(ValueError, match="categories"):
        co.load(p)
    np.savez(p, q=np.full((K, K), 2.0, np.float32), categories=np.array(vocabulary.CATEGORIES))
    with pytest.raises(ValueError, match="'q'"):
        co.load(p)
    np.savez(p, categories=np.array(vocabulary.CATEGORIES))
    with pytest.raises(ValueError, match="missing field"):
        co.load(p)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="junk.npz"):
        co.load(tmp_path / "junk.npz")
