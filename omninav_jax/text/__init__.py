"""Text side of the system: the category vocabulary, the attribute lexicon, caption embeddings."""
