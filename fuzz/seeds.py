"""Seed corpora for the atheris harnesses, made from the golden vectors.

Every ``*_hex`` value in ``specs/vectors/*.json`` is a seed: frames and streams
for the framer, payloads for the decoder. The corpora live in ``fuzz/corpus/``
(git-ignored) and grow between runs with what the fuzzer finds.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fuzz import CORPUS_DIR, VECTORS_DIR

#: Text the board prints onto the data line, glued to the next frame (§6.2 #5).
QUEUE_FULL = b"UART Queue full!\r\n"


def _hex_values(doc: Any, suffixes: tuple[str, ...]) -> Iterator[bytes]:
    if isinstance(doc, dict):
        for key, value in doc.items():
            if isinstance(value, str) and key.endswith(suffixes):
                try:
                    yield bytes.fromhex(value)
                except ValueError:
                    continue
            else:
                yield from _hex_values(value, suffixes)
    elif isinstance(doc, list):
        for value in doc:
            yield from _hex_values(value, suffixes)


def vector_values(suffixes: tuple[str, ...], vectors: Path = VECTORS_DIR) -> list[bytes]:
    """Every distinct hex value under a key ending in one of ``suffixes``, in file order."""
    seen: dict[bytes, None] = {}
    for path in sorted(vectors.glob("*.json")):
        for value in _hex_values(json.loads(path.read_text()), suffixes):
            seen.setdefault(value, None)
    return list(seen)


def framer_seeds() -> list[bytes]:
    frames = vector_values(("frame_hex", "stream_hex", "encoded_hex"))
    stream = b"".join(f for f in frames if f.endswith(b"\x00"))
    glued = [QUEUE_FULL + f for f in frames[:8]]
    return [*frames, stream, *glued, QUEUE_FULL * 20]


def decoder_seeds() -> list[bytes]:
    return [p for p in vector_values(("payload_hex", "decoded_hex")) if p]


SEEDS = {"framer": framer_seeds, "decoder": decoder_seeds}


def write_corpus(harness: str, root: Path = CORPUS_DIR) -> tuple[Path, int]:
    """Make ``root/harness`` and add the seeds it lacks; (directory, files in it)."""
    corpus = root / harness
    corpus.mkdir(parents=True, exist_ok=True)
    for seed in SEEDS[harness]():
        name = "seed-" + hashlib.sha1(seed).hexdigest()[:16]
        path = corpus / name
        if not path.exists():
            path.write_bytes(seed)
    return corpus, sum(1 for _ in corpus.iterdir())
