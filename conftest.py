"""Collection rules for the whole checkout (not shipped with the package)."""
