"""The configs shipped with robotd (the repository's configs/ folder, installed as package data),
found by name from any folder: `robotd sim paper-s1`, `robotd demo lab-s3`."""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

PACKAGE = "robotd.shipped_configs"  # pyproject maps it onto configs/


def _folder():  # noqa: ANN202 — a Traversable (a Path for every install mode we use)
    try:
        return resources.files(PACKAGE)
    except ModuleNotFoundError:
        # an editable install maps only top-level packages: the checkout's own configs/ folder
        return Path(__file__).resolve().parents[2] / "configs"


def names() -> list[str]:
    """Names of the shipped scenario configs (without .yaml), sorted."""
    return sorted(p.name[:-5] for p in _folder().iterdir() if p.name.endswith(".yaml"))


def describe(name: str) -> str:
    """The first comment line of a shipped config: what it is."""
    words: list[str] = []
    for line in (_folder() / f"{name}.yaml").read_text(encoding="utf-8").splitlines():
        if not line.startswith("#") or not line.strip("# "):
            break
        words.append(line.lstrip("# ").strip())
    text = " ".join(words)
    end = re.search(r"(?<!Figs)(?<!Fig)(?<!eq)(?<!e\.g)\.\s", text)  # the first sentence
    return text if end is None else text[: end.start() + 1]


def path_of(name: str) -> Path:
    return Path(str(_folder() / f"{name}.yaml"))


def resolve(arg: str | Path) -> Path:
    """A path that exists is used as given; otherwise a bare name (``paper-s1`` or
    ``paper-s1.yaml``, optionally ``configs/…``) is looked up among the shipped configs."""
    p = Path(arg)
    if p.exists():
        return p
    stem = p.name[:-5] if p.name.endswith(".yaml") else p.name
    if (len(p.parts) == 1 or p.parts[:-1] == ("configs",)) and stem in names():
        return path_of(stem)
    return p  # not ours: the loader reports it as not found
