"""A verifier's fitted state in a model file: plain types and arrays out, every field
checked on the way back in (the operating point and final score that every verifier holds;
each verifier adds its own parts)."""

from __future__ import annotations

import numpy as np
from sklearn.utils.validation import check_is_fitted

from .. import _schema
from ..fusion import FUSIONS

__all__ = ["MAX_GAMMA", "VerifierFiles"]

#: fitted attributes every saved verifier holds
_SAVED_COMMON = (
    "classes_",
    "n_features_in_",
    "threshold_",
    "class_thresholds_",
    "fusion_",
    "fusion_gamma_",
    "fusion_b_",
)
#: fitted attributes a model file of format 3 (before the blend) lacks
_SAVED_SINCE_4 = ("fusion_", "fusion_b_")
#: the largest fusion exponent a model file may hold
MAX_GAMMA = 100.0


class VerifierFiles:
    """Model-file methods of :class:`~valid_sklearn.verifiers.OperatingPointMixin`."""

    #: the verifier's name in a model file, its own fitted attributes and stored parts
    _KIND = ""
    _SAVED_FITTED: tuple[str, ...] = ()
    _SAVED_PARTS: tuple[str, ...] = ()
    #: stored parts a model file holds only where fitted (newer options)
    _OPTIONAL_PARTS: tuple[str, ...] = ()
    #: fitted attributes saved only where they are not None (newer options)
    _SAVED_OPTIONAL: tuple[str, ...] = ()
    #: ... and those saved only where they are not 0 (a model without them keeps its bytes)
    _SAVED_NONZERO: tuple[str, ...] = ()

    def _to_arrays(self) -> dict:
        """The fitted state as plain types and arrays (what a safe model file holds)."""
        check_is_fitted(self)
        fitted = {name: getattr(self, name) for name in (*_SAVED_COMMON, *self._SAVED_FITTED)}
        fitted["n_features_in_"] = int(fitted["n_features_in_"])
        for name in self._SAVED_OPTIONAL:
            if getattr(self, name, None) is not None:
                fitted[name] = getattr(self, name)
        for name in self._SAVED_NONZERO:
            if getattr(self, name, 0):
                fitted[name] = getattr(self, name)
        params = self.get_params()
        params["ground_truth"] = None  # a fit-time input, not part of the model
        if hasattr(self, "feature_names_in_"):
            fitted["feature_names_in_"] = [str(n) for n in self.feature_names_in_]
        return {
            "kind": self._KIND,
            "params": params,
            "fitted": fitted,
            **self._saved_parts(),
        }

    def _saved_parts(self) -> dict:
        return {}

    @classmethod
    def _from_arrays(cls, arrays, where: str = "verifier", format_version: int = 4):
        """Rebuild a fitted verifier from :meth:`_to_arrays`, every field checked first."""
        arrays = _schema.fields(
            arrays,
            where,
            ("kind", "params", "fitted", *cls._SAVED_PARTS, *cls._OPTIONAL_PARTS),
            ("params", "fitted", *cls._SAVED_PARTS),
        )
        params = _schema.fields(arrays["params"], f"{where} params", cls._get_param_names())
        params = _schema.machine_threads(params)
        self = cls(**params)
        try:
            self._validate_params()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where} params: {exc}") from exc
        names = (*_SAVED_COMMON, *cls._SAVED_FITTED)
        required = [n for n in names if n not in _SAVED_SINCE_4 or format_version >= 4]
        f = _schema.fields(
            arrays["fitted"],
            f"{where} fitted",
            (*names, *cls._SAVED_OPTIONAL, *cls._SAVED_NONZERO, "feature_names_in_"),
            required,
        )
        at = f"{where} fitted, field"
        n = self.n_features_in_ = _schema.count(f["n_features_in_"], f"{at} 'n_features_in_'")
        classes = np.asarray(f["classes_"])
        if classes.shape != (2,) or classes.dtype.kind not in "iufbUO":
            raise ValueError(
                f"{at} 'classes_': got {f['classes_']!r}; expected the two class labels"
            )
        self.classes_ = classes
        self.threshold_ = _schema.number(f["threshold_"], f"{at} 'threshold_'", 0.0, 1.0)
        self.class_thresholds_ = _schema.number_map(
            f["class_thresholds_"], f"{at} 'class_thresholds_'", 0.0, 1.0
        )
        self.fusion_gamma_ = _schema.number_map(
            f["fusion_gamma_"], f"{at} 'fusion_gamma_'", 0.0, MAX_GAMMA
        )
        self.fusion_ = f.get("fusion_", self.fusion if self.fusion != "blend" else "power")
        if self.fusion_ not in FUSIONS:
            raise ValueError(
                f"{at} 'fusion_': got {self.fusion_!r}; expected one of {list(FUSIONS)}"
            )
        self.fusion_b_ = _schema.number_map(f.get("fusion_b_", {}), f"{at} 'fusion_b_'", 0.0, 1.0)
        if self.fusion_ == "blend" and "" not in self.fusion_b_:
            raise ValueError(
                f"{at} 'fusion_b_': expected an entry for '' (the classes not raced) with "
                "fusion_='blend'"
            )
        if "feature_names_in_" in f:
            names_in = f["feature_names_in_"]
            if (
                not isinstance(names_in, list)
                or len(names_in) != n
                or not all(isinstance(x, str) for x in names_in)
            ):
                raise ValueError(f"{at} 'feature_names_in_': expected {n} feature names (str)")
            self.feature_names_in_ = np.asarray(names_in, dtype=object)
        self.weight_2d_ = self.floor_2d_ = 0.0  # no image model, unless the parts hold one
        self._restore(f, arrays, where, n)
        return self

    def _restore(self, fitted: dict, arrays: dict, where: str, n_features: int) -> None:
        """Set the subclass's own fitted state from checked fields."""
