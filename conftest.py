"""Collection rules for the whole checkout (not shipped with the package)."""

# The old module paths re-export their new homes for one release and warn on import;
# tests/test_layout.py checks them, the doctest collector must not import them.
collect_ignore = [
    "valid_sklearn/baselines.py",
    "valid_sklearn/hgb_verifier.py",
    "valid_sklearn/operating_point.py",
    "valid_sklearn/pair_fusion.py",
    "valid_sklearn/verifier.py",
]
