"""One switch for every progress bar: shown on a terminal, silenced on request."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tqdm import tqdm

#: "0" silences every bar, "1" shows them even off a terminal; unset: terminal only.
ENV = "VALID_SKLEARN_PROGRESS"


def progress_bar(iterable=None, *, show: bool | None = None, **kwargs) -> tqdm:
    """A tqdm bar; ``show=None`` defers to ``$VALID_SKLEARN_PROGRESS``, then to the terminal."""
    from tqdm.auto import tqdm  # on first use: commands without a bar do not pay for it

    if show is None:
        show = {"0": False, "1": True}.get(os.environ.get(ENV, ""))
    return tqdm(iterable, disable=None if show is None else not show, **kwargs)
