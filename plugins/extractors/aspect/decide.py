"""From the aspect model's scores to the extractor's answer: a marker, a question, or "not
understood".

Each aspect moves when its two directions together are more likely than standing still, in the
direction that is at least ``min_confidence`` likely. When the two directions of a parameter
are within ``ask_margin`` of each other (their difference over their sum), the prompt is asked
about instead ("More distance from the vase, or less?"), the other parameters it settled kept in
both options. A prompt that moves nothing is not understood.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from chatmpc_core import Intent
from chatmpc_core.language.intents import IntentSpec, combine, direction_question, understood
from chatmpc_plugins.extractors.aspect.data import Aspect
from chatmpc_plugins.extractors.aspect.model import SIGNS


def intent_for(intents: Sequence[IntentSpec], param: str, sign: int) -> IntentSpec | None:
    """The intent that moves ``param`` by ``sign``, one that moves nothing else first."""
    found = [i for i in intents if i.marker.get(param) == sign]
    return min(found, key=lambda i: sum(1 for v in i.marker.values() if v), default=None)


def components(probs: np.ndarray, aspects: Sequence[Aspect], min_confidence: float,
               ask_margin: float) -> tuple[dict[str, int], dict[str, float], Aspect | None, float]:
    """The signs the scores give (moved components only), each one's probability, the first
    aspect whose direction is in doubt (or None), and the largest probability of moving."""
    moves, sure, torn, most = {}, {}, None, 0.0
    for aspect, p in zip(aspects, probs):
        allowed = [SIGNS.index(0)] + [SIGNS.index(s) for s in aspect.signs]
        q = np.zeros(3)
        q[allowed] = p[allowed] / max(float(p[allowed].sum()), 1e-12)
        up, down = float(q[SIGNS.index(1)]), float(q[SIGNS.index(-1)])
        moving = up + down
        most = max(most, moving)
        if moving < 0.5:
            continue
        if len(aspect.signs) == 2 and abs(up - down) / moving < ask_margin:
            torn = torn or aspect
            continue
        sign, p_sign = (1, up) if up >= down else (-1, down)
        if p_sign >= min_confidence:
            moves[aspect.name], sure[aspect.name] = sign, p_sign
    return moves, sure, torn, most


def answer(prompt: str, probs: np.ndarray, aspects: Sequence[Aspect], intents: Sequence[IntentSpec],
           min_confidence: float, ask_margin: float) -> Intent:
    moves, sure, torn, most = components(probs, aspects, min_confidence, ask_margin)
    if torn is not None:
        return Intent.asking(prompt, direction_question(torn.name, intents, moves), most)
    if not moves:
        return Intent.not_understood(prompt, most)
    confidence = min(sure.values())
    whole = [i for i in intents if {k: v for k, v in i.marker.items() if v} == moves]
    if whole:
        return understood(whole[0], prompt, confidence)
    matched = [intent_for(intents, k, v) for k, v in moves.items()]
    if any(m is None for m in matched):  # a sign no intent gives: cannot be said back, not guessed
        return Intent.not_understood(prompt, confidence)
    return combine(prompt, matched, intents, confidence, yielding=False)
