"""The text embedder's caches: each string reaches the model once, the LRU tier is bounded and keeps what
is used, pinned strings survive it, and every cached vector is its own string's (a fake model, no MiniLM)."""

from __future__ import annotations

import hashlib

import numpy as np

from services.perception.text_embedding import TextEmbedder


class FakeModel:
    """A stand-in for SentenceTransformer: a fixed unit vector per string (from its hash); logs calls."""

    def __init__(self) -> None:
        self.calls: list[list[str]] = []

    @staticmethod
    def vector(text: str) -> np.ndarray:
        seed = int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "little")
        v = np.random.default_rng(seed).normal(size=8).astype(np.float32)
        return v / np.linalg.norm(v)

    def encode(self, texts: list[str], **_: object) -> np.ndarray:
        self.calls.append(list(texts))
        return np.stack([self.vector(t) for t in texts])


def embedder(cache_max: int = 50_000) -> tuple[TextEmbedder, FakeModel]:
    e = TextEmbedder(cache_max=cache_max)
    e._model = FakeModel()
    return e, e._model


def test_each_string_reaches_the_model_once() -> None:
    e, model = embedder()
    e.embed(["a red chair", "a bed"])
    e.embed(["a bed", "a red chair", "a lamp"])
    assert model.calls == [["a red chair", "a bed"], ["a lamp"]]
    assert (e.encode_calls, e.encoded_texts) == (2, 3)


def test_cached_vectors_are_their_own_strings_whatever_the_batch() -> None:
    """A cache keyed on anything but the whole text (the kind, the first word, a position) fails here:
    strings that share words come back in shuffled batches and each must be the model's vector for it."""
    e, _ = embedder()
    texts = ["red chair", "blue chair", "red round chair", "chair", "red rectangular table", "table"]
    e.pin(texts[:2])
    e.embed(texts[2:4])
    for order in (texts, texts[::-1], texts[1::2] + texts[::2]):
        got = e.embed(order)
        assert all(np.array_equal(v, FakeModel.vector(t)) for t, v in zip(order, got))


def test_lru_tier_is_bounded_and_drops_the_least_recently_used() -> None:
    e, model = embedder(cache_max=2)
    e.embed(["a"])
    e.embed(["b"])
    e.embed(["a"])          # a is now the most recent
    e.embed(["c"])          # over the bound: b goes, a stays
    assert len(e._cache) == 2
    model.calls.clear()
    e.embed(["a", "c"])
    assert model.calls == []
    e.embed(["b"])
    assert model.calls == [["b"]]


def test_pinned_strings_take_one_call_and_survive_eviction() -> None:
    e, model = embedder(cache_max=1)
    assert e.pin(["white sofa", "sofa", "white sofa"]) == 2
    assert model.calls == [["white sofa", "sofa"]]
    for k in range(5):              # unique captions churn the LRU tier
        e.embed([f"caption {k}"])
    model.calls.clear()
    e.embed(["sofa", "white sofa"])
    assert model.calls == []
    assert e.pin(["sofa"]) == 0


def test_pinning_a_cached_string_keeps_its_vector_and_calls_nothing() -> None:
    e, model = embedder()
    first = e.embed(["green plant"])[0]
    model.calls.clear()
    assert e.pin(["green plant"]) == 0 and model.calls == []
    assert np.array_equal(e.embed(["green plant"])[0], first)


def test_sharing_the_model_starts_with_cold_caches() -> None:
    e, model = embedder()
    e.pin(["bed"])
    other = e.sharing_model()
    assert other._model is model
    other.embed(["bed"])
    assert model.calls[-1] == ["bed"]


def test_concurrent_callers_encode_a_new_string_once() -> None:
    """The lock spans look-up and encode: a VQA thread and the worker asking for the same new string at
    once make one model call, not two (and never mutate the LRU order under each other)."""
    import threading
    import time

    class SlowModel(FakeModel):
        def encode(self, texts: list[str], **kw: object) -> np.ndarray:
            time.sleep(0.05)        # a real encode takes tens of ms; the other caller arrives meanwhile
            return super().encode(texts, **kw)

    e = TextEmbedder()
    e._model = model = SlowModel()
    start = threading.Barrier(2)

    def ask() -> None:
        start.wait()
        e.embed(["a black round stool"])

    threads = [threading.Thread(target=ask) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert model.calls == [["a black round stool"]]
