"""A blendshape rig as FPC sees it: ordered shape-key names, halves and mirror pairs.

Halves and mirror pairs come from name rules (ARKit names, ``_L/_R``, ``Left/Right``,
``.L/.R``, ``L_/R_``) and can be overridden per key by the user.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field

import numpy as np

from ..common.regions import HALVES, LOWER, UPPER

# Checked in order on the lower-cased name with separators removed; first hit wins.
# Lower-face words come first so that "cheekPuff" and "mouthFrown" land in the lower
# half even though "cheek" or "frown" alone could be either.
_HALF_RULES: tuple[tuple[str, str], ...] = (
    ("cheekpuff", LOWER),
    ("puff", LOWER),
    ("cheeksquint", UPPER),
    ("mouth", LOWER),
    ("jaw", LOWER),
    ("lip", LOWER),
    ("chin", LOWER),
    ("tongue", LOWER),
    ("teeth", LOWER),
    ("smile", LOWER),
    ("viseme", LOWER),
    ("pucker", LOWER),
    ("funnel", LOWER),
    ("brow", UPPER),
    ("eye", UPPER),
    ("lid", UPPER),
    ("blink", UPPER),
    ("squint", UPPER),
    ("sneer", UPPER),
    ("nose", UPPER),
    ("nostril", UPPER),
    ("forehead", UPPER),
    ("cheek", UPPER),
)

# Side tokens, checked in order; the first pattern that matches names the side. Each
# pattern's group 1 holds the token. Lower-case "left"/"right" must stand alone as a word
# so that "bright" or "upright" are not read as sides.
_SIDE_PATTERNS: tuple[re.Pattern[str], ...] = (
    re.compile(r"(?<=[_.\-])([LRlr])$"),
    re.compile(r"^([LRlr])(?=[_.\-])"),
    re.compile(
        r"(Left|Right|LEFT|RIGHT|(?<![A-Za-z])left(?![a-z])|(?<![A-Za-z])right(?![a-z]))"
        r"(?!.*(?:Left|Right|LEFT|RIGHT|(?<![A-Za-z])left(?![a-z])|(?<![A-Za-z])right(?![a-z])))"
    ),
)
_OPPOSITE = {
    "L": "R", "R": "L", "l": "r", "r": "l",
    "Left": "Right", "Right": "Left", "left": "right", "right": "left",
    "LEFT": "RIGHT", "RIGHT": "LEFT",
}  # fmt: skip


class RigError(ValueError):
    """A rig that FPC cannot work with (no shape keys, mismatched identities, ...)."""


def half_from_name(name: str) -> str | None:
    """Return ``"upper"``/``"lower"`` for a shape-key name, or None if no rule matches."""
    flat = re.sub(r"[^a-z0-9]", "", name.lower())
    for word, half in _HALF_RULES:
        if word in flat:
            return half
    return None


def _side_token(name: str) -> re.Match[str] | None:
    for pattern in _SIDE_PATTERNS:
        match = pattern.search(name)
        if match:
            return match
    return None


def mirrored_name(name: str) -> str | None:
    """The name with its side token swapped (``eyeBlink_L`` -> ``eyeBlink_R``), or None."""
    match = _side_token(name)
    if match is None:
        return None
    return name[: match.start(1)] + _OPPOSITE[match.group(1)] + name[match.end(1) :]


def split_side(name: str) -> tuple[str, str | None]:
    """Naming-style-free form of a key name: ``(base, side)``.

    ``base`` is the name without its side token, lower-cased, separators removed;
    ``side`` is ``"L"``, ``"R"`` or None. ``eyeBlink_L``, ``eyeBlinkLeft``,
    ``eye_blink.L`` and ``L_eyeBlink`` all give ``("eyeblink", "L")``.
    """
    match = _side_token(name)
    side = None
    if match is not None:
        side = match.group(1)[0].upper()
        name = name[: match.start(1)] + name[match.end(1) :]
    return re.sub(r"[^a-z0-9]", "", name.lower()), side


@dataclass
class RigSpec:
    """Ordered shape keys of a rig with their halves and left/right mirror pairs.

    ``halves[i]`` is ``"upper"`` or ``"lower"`` for key ``key_names[i]``;
    ``mirror[i]`` is the index of key i's mirror twin (i itself for centre keys).
    ``unassigned`` lists keys no name rule placed (they default to the lower half).
    """

    key_names: list[str]
    halves: list[str]
    mirror: list[int]
    unassigned: list[str] = field(default_factory=list)

    @classmethod
    def from_names(
        cls,
        key_names: list[str] | tuple[str, ...],
        half_overrides: dict[str, str] | None = None,
        mirror_overrides: dict[str, str] | None = None,
    ) -> RigSpec:
        """Derive halves and mirror pairs from names, then apply the user's overrides.

        ``half_overrides`` maps key name -> "upper"/"lower". ``mirror_overrides`` maps a
        key name to its twin's name, or to "" to mark it as a centre key (no twin).
        """
        names = [str(n) for n in key_names]
        if not names:
            raise RigError("the rig has no shape keys: add shape keys (besides Basis) first")
        if len(set(names)) != len(names):
            dupes = sorted({n for n in names if names.count(n) > 1})
            raise RigError(f"duplicate shape-key names: {', '.join(dupes)}")
        index = {n: i for i, n in enumerate(names)}
        half_overrides = dict(half_overrides or {})
        mirror_overrides = dict(mirror_overrides or {})
        _check_known(half_overrides, index, "half override")
        _check_known(mirror_overrides, index, "mirror override")

        halves: list[str] = []
        unassigned: list[str] = []
        for name in names:
            if name in half_overrides:
                half = half_overrides[name]
                if half not in HALVES:
                    raise RigError(
                        f"half override for {name!r} must be 'upper' or 'lower', not {half!r}"
                    )
            else:
                half = half_from_name(name)
                if half is None:
                    unassigned.append(name)
                    half = LOWER
            halves.append(half)

        mirror = list(range(len(names)))
        for i, name in enumerate(names):
            twin = mirrored_name(name)
            if twin is not None and twin in index:
                mirror[i] = index[twin]
        for name, twin in mirror_overrides.items():
            i = index[name]
            old = mirror[i]
            if old != i:
                mirror[old] = old
            if twin == "":
                mirror[i] = i
                continue
            if twin not in index:
                raise RigError(f"mirror override {name!r} -> {twin!r}: no shape key named {twin!r}")
            j = index[twin]
            if mirror[j] != j:
                mirror[mirror[j]] = mirror[j]
            mirror[i], mirror[j] = j, i
        return cls(names, halves, mirror, unassigned)

    @property
    def size(self) -> int:
        """Number of shape keys m."""
        return len(self.key_names)

    def half_mask(self, half: str) -> np.ndarray:
        """Boolean mask ``(m,)`` of the keys in ``half``."""
        if half not in HALVES:
            raise ValueError(f"half must be 'upper' or 'lower', not {half!r}")
        return np.array([h == half for h in self.halves], dtype=bool)

    def mirror_pairs(self) -> list[tuple[str, str]]:
        """Each left/right pair once, as (name, twin) in key order."""
        return [(self.key_names[i], self.key_names[j]) for i, j in enumerate(self.mirror) if j > i]

    def subset(self, names: list[str]) -> RigSpec:
        """The spec of keys ``names`` only (in this spec's order): their halves, and their
        twins where both are kept (a key whose twin is dropped becomes a centre key)."""
        wanted = set(names)
        missing = sorted(wanted - set(self.key_names))
        if missing:
            raise RigError(f"no shape keys named {', '.join(missing)}")
        keep = [i for i, n in enumerate(self.key_names) if n in wanted]
        new = {old: k for k, old in enumerate(keep)}
        return RigSpec(
            [self.key_names[i] for i in keep],
            [self.halves[i] for i in keep],
            [new.get(self.mirror[i], k) for k, i in enumerate(keep)],
            [n for n in self.unassigned if n in wanted],
        )

    def mirror_weights(self, weights: np.ndarray) -> np.ndarray:
        """Mirror poses ``(..., m)`` by swapping the weights of every twin pair."""
        return np.asarray(weights)[..., self.mirror]

    def to_dict(self) -> dict:
        """JSON-ready description (used in dataset manifests)."""
        return {
            "key_names": list(self.key_names),
            "halves": list(self.halves),
            "mirror_pairs": [list(p) for p in self.mirror_pairs()],
        }

    @classmethod
    def from_dict(cls, data: dict) -> RigSpec:
        """Inverse of :meth:`to_dict`; the stored halves and pairs win over name rules."""
        names = list(data["key_names"])
        halves = dict(zip(names, data["halves"], strict=True))
        spec = cls.from_names(names, half_overrides=halves)
        index = {n: i for i, n in enumerate(names)}
        mirror = list(range(len(names)))
        for a, b in data.get("mirror_pairs", []):
            if a not in index or b not in index:
                raise RigError(f"mirror pair {a!r}/{b!r} names a key the rig does not have")
            mirror[index[a]], mirror[index[b]] = index[b], index[a]
        spec.mirror = mirror
        return spec


def overrides_to_json(half_overrides: dict[str, str], mirror_overrides: dict[str, str]) -> str:
    """Serialise user overrides for storage on a Blender object (custom property)."""
    return json.dumps({"halves": half_overrides, "mirror": mirror_overrides}, sort_keys=True)


def overrides_from_json(text: str) -> tuple[dict[str, str], dict[str, str]]:
    """Parse what :func:`overrides_to_json` wrote; empty text means no overrides."""
    if not text:
        return {}, {}
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RigError(f"rig overrides are not valid JSON ({exc}); clear the overrides") from exc
    if not isinstance(data, dict):
        raise RigError("rig overrides must be a JSON object; clear the overrides")
    halves, mirror = data.get("halves", {}), data.get("mirror", {})
    if not isinstance(halves, dict) or not isinstance(mirror, dict):
        raise RigError("rig overrides: 'halves' and 'mirror' must be objects; clear the overrides")
    return {str(k): str(v) for k, v in halves.items()}, {str(k): str(v) for k, v in mirror.items()}


def check_same_keys(reference: list[str], other: list[str], other_label: str) -> None:
    """Raise RigError naming the differences if ``other`` does not have the same keys."""
    if list(reference) == list(other):
        return
    missing = [n for n in reference if n not in other]
    extra = [n for n in other if n not in reference]
    parts = []
    if missing:
        parts.append(f"missing {', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}")
    if extra:
        parts.append(f"extra {', '.join(extra[:8])}{' ...' if len(extra) > 8 else ''}")
    if not parts:
        parts.append("same keys in a different order")
    raise RigError(
        f"{other_label}: shape keys do not match the target rig ({'; '.join(parts)}). "
        "Identities must share the same shape keys in the same order."
    )


def _check_known(overrides: dict[str, str], index: dict[str, int], what: str) -> None:
    unknown = [n for n in overrides if n not in index]
    if unknown:
        raise RigError(f"{what} names unknown shape keys: {', '.join(unknown)}")
