"""The decoding mask agrees with the strict token parser, and masked decodes always parse."""

from __future__ import annotations

import numpy as np
import pytest

from leaps_mj.dsl.grammar import (
    BatchGrammar,
    GrammarConfig,
    GrammarError,
    is_valid_prefix,
    prefix_mask,
)
from leaps_mj.dsl.parser import ParseError, parse_tokens
from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
from leaps_mj.dsl.tokens import LANGUAGE_SIZE, PARAM_LO, PROBES, VOCAB_SIZE, Tok


def _parses(ids: list[int]) -> bool:
    try:
        parse_tokens(ids, PARAM_LO[np.asarray(ids, np.int64)] if ids else [])
    except ParseError:
        return False
    return True


def _oracle(prefix: list[int], max_tokens: int) -> np.ndarray:
    """Allowed next tokens by brute force with the strict parser.

    A prefix is completable iff some suffix ``[condition] [DO] END*`` makes it parse: the
    shortest completion never needs anything else (close the header, then every open block).
    """
    allowed = np.zeros(LANGUAGE_SIZE, bool)
    if Tok.EOS in prefix:
        allowed[Tok.PAD] = True
        return allowed
    allowed[Tok.EOS] = _parses(prefix)
    for tok in Tok:
        if tok in (Tok.PAD, Tok.EOS):
            continue
        seq = [*prefix, int(tok)]
        room = max_tokens - len(seq)
        allowed[tok] = room >= 0 and any(
            _parses(seq + head + [Tok.END] * k)
            for head in ([], [Tok.NEAR_GOAL], [Tok.DO], [Tok.NEAR_GOAL, Tok.DO])
            for k in range(room - len(head) + 1)
        )
    return allowed


def _random_prefixes(rng: np.random.Generator, n: int, max_tokens: int) -> list[list[int]]:
    """Masked random walks of random length, biased toward blocks and NOTs (deep, tight states)."""
    g = BatchGrammar(GrammarConfig(max_tokens=max_tokens))
    weights = np.ones(LANGUAGE_SIZE)
    weights[[Tok.WHILE, Tok.IF, Tok.NOT, Tok.ELSE]] = 3.0
    out = []
    for _ in range(n):
        state, ids = g.initial(1), []
        for _ in range(int(rng.integers(0, g.steps + 2))):
            m = g.mask(state)[0]
            p = np.where(m, weights, 0.0)
            tok = int(rng.choice(LANGUAGE_SIZE, p=p / p.sum()))
            ids.append(tok)
            state = g.step(state, np.array([tok]))
        out.append(ids)
    return out


@pytest.mark.parametrize("max_tokens", [7, 12])
def test_mask_matches_strict_parser(max_tokens: int) -> None:
    rng = np.random.default_rng(0)
    for prefix in _random_prefixes(rng, 150, max_tokens):
        expect = _oracle(prefix, max_tokens)
        got = prefix_mask(prefix, GrammarConfig(max_tokens=max_tokens))
        assert (got == expect).all(), (
            [Tok(t).name for t in prefix],
            [Tok(t).name for t in np.flatnonzero(got != expect)],
        )
        assert got.any()


def test_mask_matches_parser_on_sampled_program_prefixes() -> None:
    rng = np.random.default_rng(1)
    sampler = ProgramSampler(SamplerConfig(min_tokens=5, max_tokens=20))
    for _ in range(20):
        ids = [int(t) for t in sampler.sample(rng).to_tokens().ids]
        for cut in sorted(set(rng.integers(0, len(ids) + 1, size=4).tolist())):
            prefix = ids[:cut]
            got = prefix_mask(prefix, GrammarConfig(max_tokens=20))
            assert (got == _oracle(prefix, 20)).all(), [Tok(t).name for t in prefix]


def test_sampled_programs_step_through_the_mask() -> None:
    rng = np.random.default_rng(2)
    sampler = ProgramSampler(SamplerConfig())
    g = BatchGrammar(GrammarConfig(max_tokens=64))
    for _ in range(50):
        ids = sampler.sample(rng).to_tokens().ids
        assert is_valid_prefix(ids)
        state = g.initial(1)
        for tok in ids:
            state = g.step(state, np.array([tok]))
        assert g.accepts(state)[0] and g.mask(state)[0, Tok.EOS]


def test_batched_random_masked_decodes_always_parse() -> None:
    """Any token choice inside the mask ends in EOS within the budget and parses strictly."""
    rng = np.random.default_rng(3)
    for max_tokens, max_depth in ((64, None), (9, None), (30, 2)):
        g = BatchGrammar(GrammarConfig(max_tokens=max_tokens, max_depth=max_depth))
        b = 256
        state = g.initial(b)
        seqs = np.zeros((b, g.steps), np.int64)
        # Logits that favour opening blocks: the hardest case for the length budget.
        bias = np.zeros(LANGUAGE_SIZE)
        bias[[Tok.WHILE, Tok.IF, Tok.NOT]] = 2.0
        for t in range(g.steps):
            m = g.mask(state)
            assert m.any(axis=1).all()
            logits = rng.gumbel(size=(b, LANGUAGE_SIZE)) + bias
            tok = np.where(m, logits, -np.inf).argmax(axis=1)
            seqs[:, t] = tok
            state = g.step(state, tok)
        assert (state.phase == 4).all()  # every row reached EOS
        for row in seqs:
            program = parse_tokens(row, PARAM_LO[row])
            assert len(program) <= max_tokens
            if max_depth is not None:
                from leaps_mj.dsl.ast import depth

                assert depth(program.body) <= max_depth


def test_step_rejects_a_masked_token() -> None:
    g = BatchGrammar()
    with pytest.raises(GrammarError, match="END not allowed at position 0"):
        g.step(g.initial(1), np.array([Tok.END]))


def test_zero_budget_allows_only_eos() -> None:
    m = prefix_mask([], GrammarConfig(max_tokens=0))
    assert np.flatnonzero(m).tolist() == [Tok.EOS]


def test_a_models_mask_is_the_languages_cut_at_its_vocabulary() -> None:
    """The VAE reads the language's first VOCAB_SIZE token ids (no probe): its mask is the
    language's without the probes' columns, and it still always has a condition to offer."""
    rng = np.random.default_rng(4)
    assert min(PROBES) == VOCAB_SIZE and max(PROBES) + 1 == LANGUAGE_SIZE
    for prefix in _random_prefixes(rng, 200, 12):
        prefix = [t for t in prefix if t < VOCAB_SIZE]
        if not is_valid_prefix(prefix, GrammarConfig(max_tokens=12)):
            continue
        full = prefix_mask(prefix, GrammarConfig(max_tokens=12))
        model = prefix_mask(prefix, GrammarConfig(max_tokens=12, vocab_size=VOCAB_SIZE))
        assert model.shape == (VOCAB_SIZE,) and model.any()
        assert (model == full[:VOCAB_SIZE]).all()
    with pytest.raises(ValueError, match="vocab_size"):
        GrammarConfig(vocab_size=int(Tok.END))
