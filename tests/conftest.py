"""Shared fixtures: rendered scenes (cached per session) and the real scenes in ../shared."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from training.sim.render import RenderedScene, render_bin_scene

REALDATA = Path(
    os.environ.get("GRASPD_REALDATA", Path(__file__).resolve().parents[2] / "shared" / "realdata")
)


@pytest.fixture(scope="session")
def realdata() -> Path:
    """The real RGB-D scenes; in CI they must be there, elsewhere their tests are skipped."""
    if not REALDATA.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"real scenes not found at {REALDATA} (set GRASPD_REALDATA)")
        pytest.skip(f"real scenes not found at {REALDATA}")
    return REALDATA


_rendered: dict[tuple, RenderedScene] = {}


@pytest.fixture(scope="session")
def rendered():
    """`rendered(seed, **kwargs)`: a cached rendered bin scene."""

    def get(seed: int, **kwargs) -> RenderedScene:
        key = (seed, tuple(sorted(kwargs.items())))
        if key not in _rendered:
            _rendered[key] = render_bin_scene(seed, **kwargs)
        return _rendered[key]

    return get


@pytest.fixture(scope="session")
def sample_scene() -> Path:
    """The scene bundled with the service (a rendered bin of 12 objects)."""
    return Path(__file__).resolve().parent.parent / "service" / "samples" / "bin-scene"


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """Five generated known-part scenes (four train, one test1), made once per session."""
    from training.data.generate import GeneratorConfig, generate

    out = tmp_path_factory.mktemp("tiny") / "data"
    generate(out, 5, "known", 2, GeneratorConfig(), workers=1)
    return out


def _start_servers(**settings):
    """Servers on free 127.0.0.1 ports, their pick records in a fresh temporary folder unless
    `data_dir` or `database_url` is given."""
    import tempfile

    from service.serve.servers import Servers
    from service.serve.settings import ServerSettings

    defaults = {"host": "127.0.0.1", "http_port": 0, "grpc_port": 0}
    if "database_url" not in settings:
        defaults["data_dir"] = Path(tempfile.mkdtemp(prefix="graspd-records-"))
    servers = Servers(ServerSettings(**{**defaults, **settings}))
    servers.start()
    return servers


@pytest.fixture(scope="session")
def server():
    """One graspd server (bundled models, default settings) for the session."""
    servers = _start_servers()
    yield servers
    servers.stop()


@pytest.fixture()
def start_servers():
    """`start_servers(**settings)`: real HTTP and gRPC servers on free 127.0.0.1 ports, warmed
    up and ready; stopped after the test."""
    started = []

    def start(**settings):
        started.append(_start_servers(**settings))
        return started[-1]

    yield start
    for servers in started:
        servers.stop()
