"""Vocabulary and attribute lexicon."""
import numpy as np
import pytest

from omninav_jax.text import lexicon, vocabulary


def test_caption_attributes_counts_lexicon_words_and_synonyms():
    v = lexicon.caption_attributes("A small white ceramic mug next to a big gray wooden table, white rim")
    want = {("colour", "white"): 2, ("size", "small"): 1, ("material", "ceramic"): 1, ("size", "large"): 1,
            ("colour", "grey"): 1, ("material", "wood"): 1}
    got = {i: c for i, c in enumerate(v) if c}
    assert got == {lexicon.attribute_id(k, w): c for (k, w), c in want.items()}
    assert lexicon.caption_attributes("").sum() == 0 and v.shape == (lexicon.NUM_ATTRIBUTES,)


def test_kinds_partition_the_attribute_vector():
    covered = np.zeros(lexicon.NUM_ATTRIBUTES, int)
    for kind in lexicon.KINDS:
        covered[lexicon.kind_slice(kind)] += 1
    assert np.all(covered == 1)


def test_unknown_names_are_clear_errors():
    with pytest.raises(KeyError, match="unknown category 'spaceship'"):
        vocabulary.category_id("spaceship")
    with pytest.raises(KeyError, match="unknown colour"):
        lexicon.attribute_id("colour", "plaid")
    with pytest.raises(KeyError, match="unknown attribute kind"):
        lexicon.attribute_id("smell", "sweet")


def test_movable_table_follows_the_papers_examples():
    table = vocabulary.movable_table()
    assert table.shape == (vocabulary.NUM_CATEGORIES,) and len(set(vocabulary.CATEGORIES)) == vocabulary.NUM_CATEGORIES
    for name in ("mug", "book", "tissue_box"):
        assert table[vocabulary.category_id(name)]
    for name in ("table", "shelf", "cabinet"):
        assert not table[vocabulary.category_id(name)]
