"""A running daemon (virtual press, paced lockstep) with its socket in a temp dir, and a main(argv) runner."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest

from pchps_daemon.cli.main import main
from pchps_daemon.ipc.testing import SocketBench
from pchps_daemon.settings import DaemonConfig, JogSettings


@pytest.fixture(scope="module")
def sb(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SocketBench]:
    # a longer jog lease than the default 0.15 s: the CLI runs as a separate process in some tests, and a
    # loaded test machine can stall it for longer than that (the lease itself is tested in tests/ipc)
    cfg = DaemonConfig(jog=JogSettings(lease_s=0.5))
    with SocketBench(tmp_path_factory.mktemp("pchps-cli"), cfg) as bench:
        yield bench


@pytest.fixture
def idle(sb: SocketBench) -> SocketBench:
    return sb.make_idle()


class Cli:
    def __init__(self, sb: SocketBench, capsys: pytest.CaptureFixture[str]) -> None:
        self.sb, self.capsys = sb, capsys

    def __call__(self, *argv: str, socket: bool = True) -> tuple[int, str, str]:
        self.capsys.readouterr()
        args = list(argv) + (["--socket", self.sb.socket_path] if socket else [])
        rc = main(args)
        out, err = self.capsys.readouterr()
        return rc, out, err

    def json(self, *argv: str) -> Any:
        rc, out, err = self(*argv, "--json")
        assert rc == 0, (err, out)
        return json.loads(out)


@pytest.fixture
def cli(idle: SocketBench, capsys: pytest.CaptureFixture[str]) -> Cli:
    return Cli(idle, capsys)
