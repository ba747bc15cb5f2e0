"""Shared fixtures: one GL context per backend for the whole session.

GL tests skip only on a laptop without GL; with CI=true a missing context is
a failure.  Every GL test checks ``ctx.error`` before and after.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import glvol

from .helpers import missing

OUTPUT_DIR = Path(__file__).resolve().parent.parent / "test-output"

_renderers: dict[str, glvol.Renderer] = {}
_failures: dict[str, str] = {}


def get_renderer(backend: str) -> glvol.Renderer:
    if backend in _failures:
        _no_context(backend, _failures[backend])
    if backend not in _renderers:
        try:
            _renderers[backend] = glvol.Renderer(backend)
        except glvol.ContextError as exc:
            _failures[backend] = str(exc)
            _no_context(backend, str(exc))
    return _renderers[backend]


def _no_context(backend: str, message: str) -> None:
    missing(f"no {backend} GL context: {message}")


@pytest.fixture
def renderer() -> glvol.Renderer:
    """The session's EGL renderer; asserts no GL error before and after the test."""
    r = get_renderer("egl")
    assert r.gl_error() == "GL_NO_ERROR"
    yield r
    assert r.gl_error() == "GL_NO_ERROR"


@pytest.fixture(scope="session")
def farm_client():
    """One local Dask cluster of 2 worker processes for every farm test (glvol.farm, glvol.sortlast)."""
    from glvol import farm

    with farm.client_for(workers=2) as client:
        yield client


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    for r in _renderers.values():
        r.release()
    _renderers.clear()


@pytest.fixture
def output_dir(request: pytest.FixtureRequest) -> Path:
    """Where a failing image test writes actual/expected/diff images."""
    path = OUTPUT_DIR / request.node.name.replace("/", "_").replace("[", "-").replace("]", "")
    path.mkdir(parents=True, exist_ok=True)
    return path
