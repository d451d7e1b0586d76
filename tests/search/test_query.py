"""Query grounding: the offline grammar, relation normalisation, errors, the LLM protocol, sequences."""
import numpy as np
import pytest

from omninav_jax.types import PREDICATES
from omninav_jax.search import query as q
from omninav_jax.text import lexicon, vocabulary

cid = vocabulary.category_id


def word(kind, i):
    return None if i < 0 else lexicon.KINDS[kind][i]


def nodes_of(g):
    out = []
    for j in range(g.category.shape[0]):
        if bool(g.node_valid[j]):
            attrs = {k: word(k, int(g.attr[j, n])) for n, k in enumerate(q.ATTR_KINDS) if int(g.attr[j, n]) >= 0}
            out.append((vocabulary.CATEGORIES[int(g.category[j])], attrs))
    return out


def edges_of(g):
    return [(int(s), PREDICATES[int(p)], int(o)) for s, p, o, v in
            zip(g.edge_src, g.edge_pred, g.edge_dst, g.edge_valid) if bool(v)]


def test_object_goal():
    g = q.parse("chair")
    assert nodes_of(g) == [("chair", {})] and edges_of(g) == [] and int(g.num_constraints) == 0
    assert int(g.target) == cid("chair")
    assert nodes_of(q.parse("Go to the couch.")) == [("sofa", {})]
    assert nodes_of(q.parse("find a tissue box")) == [("tissue_box", {})]


@pytest.mark.parametrize("text,nodes,edges", [
    ("the white plastic chair next to a table",
     [("chair", {"colour": "white", "material": "plastic"}), ("table", {})], [(0, "near", 1)]),
    ("the brown book on the shelf near the window",
     [("book", {"colour": "brown"}), ("shelf", {}), ("window", {})], [(0, "on", 1), (0, "near", 2)]),
    ("Find the large red mug on top of the wooden counter",
     [("mug", {"size": "large", "colour": "red"}), ("counter", {"material": "wood"})], [(0, "on", 1)]),
    ("a small gray vase beside the tv", [("vase", {"size": "small", "colour": "grey"}), ("tv", {})],
     [(0, "near", 1)]),
    ("the pillow under the lamp", [("pillow", {}), ("lamp", {})], [(0, "below", 1)]),
    ("the clock over the sofa", [("clock", {}), ("sofa", {})], [(0, "above", 1)]),
    ("the toy beneath the bed by the door", [("toy", {}), ("bed", {}), ("door", {})],
     [(0, "below", 1), (0, "near", 2)]),
    ("navigate to the round glass table", [("table", {"shape": "round", "material": "glass"})], []),
])
def test_fine_grained_forms(text, nodes, edges):
    g = q.parse(text)
    assert nodes_of(g) == nodes and edges_of(g) == edges
    assert int(g.num_constraints) == sum(len(a) for _, a in nodes) + len(edges)


@pytest.mark.parametrize("phrase,pred", [("beside", "near"), ("next to", "near"), ("by", "near"),
                                          ("on top of", "on"), ("under", "below"), ("beneath", "below"),
                                          ("over", "above"), ("near", "near"), ("on", "on"),
                                          ("above", "above"), ("below", "below")])
def test_relation_normalisation(phrase, pred):
    assert q.normalise_relation(phrase) == pred


@pytest.mark.parametrize("text,named", [
    ("the shiny chair", "'shiny'"), ("the chair in front of the tv", "in front of"),
    ("the xyzzy", "'the xyzzy'"), ("", "empty"), ("the mug on", "ends in a relation"),
    ("the red blue mug", "two colours"),
    ("the mug near the tv near the sofa near the bed near the table", "at most 3"),
])
def test_unparseable_queries_name_the_phrase(text, named):
    with pytest.raises(q.QueryParseError) as e:
        q.parse(text)
    assert named in str(e.value)
    with pytest.raises(q.QueryParseError):
        q.normalise_relation("inside")


class FakeLLM:
    def __init__(self, out):
        self.out, self.calls = out, []

    def __call__(self, text):
        self.calls.append(text)
        return self.out


def test_llm_parser_protocol():
    llm = FakeLLM({"target": {"category": "coffee mug", "colour": "red"},
                   "references": [{"category": "table", "material": "wooden"}],
                   "relations": [{"subject": 0, "predicate": "on top of", "object": 1}]})
    g = q.LLMAdapter(llm).parse("the red mug on the wooden table")
    assert nodes_of(g) == [("mug", {"colour": "red"}), ("table", {"material": "wood"})]
    assert edges_of(g) == [(0, "on", 1)] and llm.calls == ["the red mug on the wooden table"]
    for bad, field in [({"target": "mug"}, "'target'"), ({"target": {"category": "unicorn"}}, "unicorn"),
                       ({"target": {"category": "mug"}, "relations": [{"subject": 0}]}, "relations[0]"),
                       ({"target": {"category": "mug"}, "relations": [{"subject": 0, "predicate": "on",
                                                                       "object": 4}]}, "relation 0"),
                       ({"target": {"category": "mug", "colour": "sparkly"}}, "sparkly")]:
        with pytest.raises(q.QueryParseError) as e:
            q.LLMAdapter(FakeLLM(bad)).parse("x")
        assert field in str(e.value)


def test_sequential_grounds_on_activation():
    seq = q.SequentialQuery("find the mug, then the red book; then the zorblax")
    assert len(seq) == 3 and seq.grounded == ()
    assert nodes_of(seq.activate(1)) == [("book", {"colour": "red"})]
    assert seq.grounded == (1,)
    assert seq.activate(1) is seq.activate(1)                            # grounded once
    assert nodes_of(seq.activate(0)) == [("mug", {})]
    with pytest.raises(q.QueryParseError, match="zorblax"):               # fails only when reached
        seq.activate(2)
    with pytest.raises(IndexError):
        seq.activate(3)
    assert q.split_sequence("first find the tv then the bed") == ["find the tv", "the bed"]


def test_graph_shapes_are_static():
    a, b = q.parse("chair"), q.parse("the brown book on the shelf near the window")
    for x, y in zip(np.asarray(a.attr).shape, np.asarray(b.attr).shape):
        assert x == y
    assert a.edge_valid.shape == b.edge_valid.shape == (q.MAX_EDGES,)
