"""Text side of the system: the category vocabulary, the attribute lexicon, caption embeddings.

Entry points (submodules and the names below load on first access):
  vocabulary.CATEGORIES, vocabulary.category_id(name)   the category vocabulary K (ids are stable); also `CATEGORIES`, `category_id`
  vocabulary.movable_table()                 [K] bool, movable vs structural (the persistence check schedule)
  lexicon.caption_attributes(caption)        [A] counts of colour / material / shape / size words; also `caption_attributes`
  embedding.encode(captions)                 [n, 384] L2-normalised MiniLM-L6 sentence embeddings (loads the model); also `encode`
"""
from .. import _lazy_getattr

_API = {"CATEGORIES": "vocabulary", "NUM_CATEGORIES": "vocabulary", "category_id": "vocabulary",
        "movable_table": "vocabulary", "caption_attributes": "lexicon", "encode": "embedding"}

__all__ = ["vocabulary", "lexicon", "embedding", *_API]

__getattr__ = _lazy_getattr(__name__, _API)
