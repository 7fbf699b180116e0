"""Aspect-based direction: for every parameter an intents file moves, which way a prompt asks.

``sbert_knn`` with ``classifier: aspect`` reads a prompt once with the sentence model, whose top
layers were tuned on labelled prompts, and scores each parameter (its *aspect*: "vase",
"left front") as −1, 0 or +1 with one small attention head shared by all of them
(``model.py``); the training set is assembled in ``data.py``, trained in ``training.py`` (torch),
and kept, keyed by what it was learned from, in ``store.py``; ``decide.py`` turns the scores into
an answer, a question or "not understood".
"""
