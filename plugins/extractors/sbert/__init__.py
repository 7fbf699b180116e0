"""The parts of the sbert_knn extractor: lexicon, classifiers, data files."""
