"""Settings of the synthetic dataset, their digest (the cache folder's name) and the cache root."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from typing import Any, Dict, Tuple

__all__ = ["GENERATOR_VERSION", "SyntheticConfig", "default_cache_root"]

#: Version of the generator code; part of the digest, so bumping it regenerates cached datasets.
GENERATOR_VERSION = 1


@dataclass(frozen=True)
class SyntheticConfig:
    """Settings of the synthetic dataset (all of them enter the hash of the cache folder).

    Attributes:
        seed: master seed; a different seed gives new sequences.
        image_size: rendered image side ``S`` (square images).
        num_train_sequences, num_test_sequences: sequences per split (splits never share one).
        frames_per_sequence: frames per sequence.
        objects: procedural object names (empty: all registered ones).
        hand_model: hand model name for :func:`hogan.hand.load_hand_model`.
        texture_size: side of the hand skin texture and of the atlas charts used for rendering.
        obj_max_faces: face budget of the object meshes.
        focal: focal length in units of the image side (``fx = fy = focal * S``).
        fill: fraction of the image side spanned by the hand+object bounding sphere.
        contact_tol: allowed penetration (metres) at palm and finger contacts.
        num_test_pairs: size of the fixed evaluation pair list.
        view_jitter_deg: per-frame random rotation of the hand+object group about the sequence's
            canonical view (degrees, maximum angle).
    """

    seed: int = 0
    image_size: int = 128
    num_train_sequences: int = 48
    num_test_sequences: int = 8
    frames_per_sequence: int = 16
    objects: Tuple[str, ...] = ()
    hand_model: str = "procedural"
    texture_size: int = 256
    obj_max_faces: int = 2000
    focal: float = 2.2
    fill: float = 0.8
    contact_tol: float = 0.002
    num_test_pairs: int = 200
    view_jitter_deg: float = 35.0

    def __post_init__(self):
        if self.image_size < 16:
            raise ValueError(f"image_size must be >= 16, got {self.image_size}")
        if self.frames_per_sequence < 2:
            raise ValueError("frames_per_sequence must be >= 2 (pairs come from one sequence)")
        if self.num_train_sequences < 1 or self.num_test_sequences < 1:
            raise ValueError("num_train_sequences and num_test_sequences must be >= 1")
        object.__setattr__(self, "objects", tuple(self.objects))

    def to_dict(self) -> Dict[str, Any]:
        d = dataclasses.asdict(self)
        d["objects"] = list(self.objects)
        return d

    def digest(self) -> str:
        """Hash (12 hex digits) of the settings, the generator version and the hand / object
        models (names the cache folder, so a changed model regenerates the data)."""
        from hogan.objects.procedural import procedural_source_hash

        payload = json.dumps({"config": self.to_dict(), "version": GENERATOR_VERSION,
                              "hand": hand_digest(self.hand_model), "objects": procedural_source_hash()},
                             sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()[:12]


_HAND_DIGESTS: Dict[str, str] = {}


def hand_digest(name: str) -> str:
    """A fingerprint (12 hex digits) of the hand model's template, faces, skinning weights and
    shape blend shapes (cached per process)."""
    if name not in _HAND_DIGESTS:
        from hogan.hand import load_hand_model

        hand = load_hand_model(name)
        h = hashlib.sha256()
        for buf in (hand.v_template, hand.faces, hand.weights, hand.shapedirs):
            h.update(buf.detach().cpu().contiguous().numpy().tobytes())
        _HAND_DIGESTS[name] = h.hexdigest()[:12]
    return _HAND_DIGESTS[name]


def default_cache_root() -> str:
    """``$HOGAN_CACHE`` or ``~/.cache/hogan``: where generated datasets live."""
    return os.environ.get("HOGAN_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "hogan"))
