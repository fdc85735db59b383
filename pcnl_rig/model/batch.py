"""Batches of parameter sets: one array of shape (B,) per numeric field, so the physics steps them all at once.

Structural fields (segment count, number of layers, integer exponents, names) cannot vary inside a batch; every float
or bool field can.  Dotted paths name fields: ``"tissue.layers.0.stiffness"``, ``"deflection.natural_length_m"``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pcnl_rig.errors import ConfigError
from pcnl_rig.model.params import ModelParams
from pcnl_rig.validation import validate


def _leaves(obj: Any, prefix: str) -> Iterator[tuple[str, Any]]:
    """Every (dotted path, value) leaf of a dumped model."""
    if isinstance(obj, dict):
        for key, value in obj.items():
            yield from _leaves(value, f"{prefix}.{key}" if prefix else key)
    elif isinstance(obj, list):
        for i, value in enumerate(obj):
            yield from _leaves(value, f"{prefix}.{i}")
    else:
        yield prefix, obj


def _is_varying_kind(value: Any) -> bool:
    """Floats and bools can vary across a batch; ints and strings are structural."""
    return isinstance(value, bool | float)


def _set_path(tree: dict[str, Any], path: str, value: Any) -> None:
    parts = path.split(".")
    node: Any = tree
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


@dataclass(frozen=True)
class ParamBatch:
    """B parameter sets sharing one structure.

    :param base: the set that gives the structure and every value not varied.
    :param values: dotted path → array of shape (B,) for every varying (float or bool) field.
    """

    base: ModelParams
    values: Mapping[str, np.ndarray]
    size: int

    def get(self, path: str) -> np.ndarray:
        """The (B,) float array of one field.

        :raises ConfigError: for an unknown or structural path, listing the valid ones.
        """
        try:
            return self.values[path]
        except KeyError:
            raise ConfigError(_unknown_path_message(self.base, path)) from None

    def layer(self, field: str) -> np.ndarray:
        """The (B, n_layers) array of one layer field."""
        n = len(self.base.tissue.layers)
        return np.stack([self.get(f"tissue.layers.{i}.{field}") for i in range(n)], axis=1)

    @property
    def n_layers(self) -> int:
        return len(self.base.tissue.layers)

    def params(self, i: int) -> ModelParams:
        """The i-th set as a :class:`ModelParams`."""
        tree = self.base.model_dump(mode="python")
        for path, arr in self.values.items():
            original = _leaf_value(tree, path)
            _set_path(tree, path, bool(arr[i]) if isinstance(original, bool) else float(arr[i]))
        return ModelParams.model_validate(tree)


def _leaf_value(tree: dict[str, Any], path: str) -> Any:
    node: Any = tree
    for part in path.split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


def varying_paths(params: ModelParams) -> list[str]:
    """Every dotted path that may vary across a batch."""
    return [p for p, v in _leaves(params.model_dump(mode="python"), "") if _is_varying_kind(v)]


def _unknown_path_message(base: ModelParams, path: str) -> str:
    structural = [p for p, v in _leaves(base.model_dump(mode="python"), "") if not _is_varying_kind(v)]
    why = "is structural (it cannot vary inside a batch)" if path in structural else "is not a parameter"
    return (f"parameter path {path!r} {why}; valid paths: " + ", ".join(varying_paths(base)))


def as_batch(params: ModelParams | ParamBatch) -> ParamBatch:
    """A batch of size 1 from one set; a batch unchanged."""
    if isinstance(params, ParamBatch):
        return params
    return stack_params([params])


def stack_params(sets: list[ModelParams]) -> ParamBatch:
    """Stack parameter sets of one structure into a batch.

    :raises ConfigError: if the list is empty or the sets differ in a structural field.
    """
    if not sets:
        raise ConfigError("cannot build a parameter batch from an empty list")
    base = sets[0]
    base_leaves = dict(_leaves(base.model_dump(mode="python"), ""))
    columns: dict[str, list[float]] = {p: [] for p, v in base_leaves.items() if _is_varying_kind(v)}
    for k, item in enumerate(sets):
        leaves = dict(_leaves(item.model_dump(mode="python"), ""))
        if leaves.keys() != base_leaves.keys():
            raise ConfigError(f"parameter set {k} has a different structure (number of layers) from set 0")
        for path, value in leaves.items():
            if path in columns:
                columns[path].append(float(value))
            elif value != base_leaves[path] and path != "name" and not path.endswith(".name"):
                raise ConfigError(f"parameter set {k}: structural field {path!r} = {value!r} differs from set 0 "
                                  f"({base_leaves[path]!r}); it cannot vary inside a batch")
    values = {p: np.asarray(c, dtype=float) for p, c in columns.items()}
    return ParamBatch(base=base, values=values, size=len(sets))


def batch_from_overrides(base: ModelParams, overrides: Mapping[str, np.ndarray | list[float]],
                         *, check: bool = True) -> ParamBatch:
    """A batch that varies the named fields of ``base``.

    :param overrides: dotted path → array of shape (B,), all of one length B.
    :param check: validate every resulting set (ranges, consistency); turn off only for speed with trusted values.
    :raises ConfigError: for an unknown path (listing the valid ones), mismatched lengths or an out-of-range value.
    """
    valid = set(varying_paths(base))
    sizes = set()
    arrays: dict[str, np.ndarray] = {}
    for path, raw in overrides.items():
        if path not in valid:
            raise ConfigError(_unknown_path_message(base, path))
        arr = np.asarray(raw, dtype=float)
        if arr.ndim != 1:
            raise ConfigError(f"override {path!r} must be a 1-D array of shape (B,), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"override {path!r} contains non-finite values")
        sizes.add(arr.shape[0])
        arrays[path] = arr
    if len(sizes) > 1:
        raise ConfigError(f"overrides have different lengths {sorted(sizes)}; all must share one batch size B")
    size = sizes.pop() if sizes else 1
    if size < 1:
        raise ConfigError("overrides must have at least one value each")
    one = stack_params([base])
    values = {p: np.full(size, v[0]) for p, v in one.values.items()}
    values.update(arrays)
    batch = ParamBatch(base=base, values=values, size=size)
    if check:
        _check_ranges(batch, list(arrays))
    return batch


def _check_ranges(batch: ParamBatch, paths: list[str]) -> None:
    """Validate each set that differs from the base (only the varied fields change)."""
    if not paths:
        return
    tree = batch.base.model_dump(mode="python")
    for i in range(batch.size):
        for path in paths:
            original = _leaf_value(tree, path)
            arr = batch.values[path]
            _set_path(tree, path, bool(arr[i]) if isinstance(original, bool) else float(arr[i]))
        validate(ModelParams, tree, f"parameter batch item {i}")
