"""The systemd units and networkd files in systemd/: checked by systemd's own tools, not by eye.

- `systemd-analyze verify` loads each unit with systemd's parser against a scratch root (the system's own
  units plus ours, stub executables where ExecStart= points), and every warning it prints fails the test:
  verify exits 0 on an unknown key or a bad value, so its stderr is what counts. A unit with a typo
  proves the check can fail.
- `systemd-analyze security --offline` must rate the daemon "OK" (exposure at most EXPOSURE_BUDGET) with
  the hardening the issue asks for, and without the settings that would break a CAN daemon
  (PrivateNetwork= hides can0; RestrictRealtime= refuses SCHED_FIFO).
- Each ExecStart= command line parses with the program's own argument parser, and the bus it names is the
  interface the unit binds to.
- networkd files use only Section.Key names that this systemd-networkd knows (its gperf table is in the
  binary), and can0's bitrate is the DBC's.

Where systemd-analyze is missing, Debian's systemd package is installed for the check (as root with
apt-get); the test skips, naming why, only where that is impossible.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
UNIT_DIR = REPO / "systemd"
UNITS = ("pchps-daemon.service", "pchps-virtual-press.service")
NETWORKD = UNIT_DIR / "networkd"
# "OK" in systemd-analyze's scale starts below 5.0 ("MEDIUM"); a CAN daemon that cannot have a private
# network or forbid real-time scheduling reaches about 1.3. The budget leaves room for one more setting.
EXPOSURE_BUDGET = 2.0


def _systemd_analyze() -> str:
    found = shutil.which("systemd-analyze")
    if found:
        return found
    why = ""
    if os.geteuid() != 0:
        why = "not root"
    elif not shutil.which("apt-get"):
        why = "no apt-get (not a Debian system)"
    else:
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True, timeout=600)
        res = subprocess.run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", "systemd"],
                             env=env, capture_output=True, text=True, timeout=900)
        found = shutil.which("systemd-analyze")
        if found:
            return found
        why = f"apt-get install systemd failed: {res.stderr.strip()[-300:]}"
    pytest.skip(f"systemd-analyze is not installed and cannot be installed here ({why}); "
                "apt-get install systemd")


def _system_unit_dir() -> Path:
    for d in (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system")):
        if (d / "sysinit.target").exists():
            return d
    pytest.skip("systemd is installed without its unit directory (no sysinit.target)")


def parse_unit(path: Path) -> dict[str, list[tuple[str, str]]]:
    """Section -> [(key, value)] in file order (systemd allows repeated keys, so no dict per section)."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current: list[tuple[str, str]] | None = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], [])
            continue
        assert current is not None, f"{path.name}: {raw!r} before any [section]"
        assert "=" in line, f"{path.name}: {raw!r} is not key=value"
        key, value = line.split("=", 1)
        current.append((key.strip(), value.strip()))
    return sections


def values(unit: dict[str, list[tuple[str, str]]], section: str, key: str) -> list[str]:
    return [v for k, v in unit.get(section, []) if k == key]


def one(unit: dict[str, list[tuple[str, str]]], section: str, key: str) -> str:
    found = values(unit, section, key)
    assert len(found) == 1, f"[{section}] {key}= expected once, found {found}"
    return found[0]


@pytest.fixture(scope="module")
def analyze() -> str:
    return _systemd_analyze()


def make_root(root: Path, units: dict[str, str]) -> Path:
    """A scratch root: the system's units, ours in /etc/systemd/system, stubs for every ExecStart binary."""
    sysdir = _system_unit_dir()
    shutil.copytree(sysdir, root / "usr/lib/systemd/system", symlinks=True)
    etc = root / "etc/systemd/system"
    etc.mkdir(parents=True)
    for name, text in units.items():
        (etc / name).write_text(text)
        for line in text.splitlines():
            if line.startswith("ExecStart="):
                exe = shlex.split(line.split("=", 1)[1].lstrip("-@:+!"))[0]
                stub = root / exe.lstrip("/")
                stub.parent.mkdir(parents=True, exist_ok=True)
                stub.write_text("#!/bin/sh\nexit 0\n")
                stub.chmod(0o755)
    return root


@pytest.fixture(scope="module")
def unit_root(tmp_path_factory: pytest.TempPathFactory, analyze: str) -> Iterator[Path]:
    root = make_root(tmp_path_factory.mktemp("systemd-root"), {u: (UNIT_DIR / u).read_text() for u in UNITS})
    yield root


def verify(analyze: str, root: Path, *units: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([analyze, "verify", "--man=no", "--generators=no", f"--root={root}", *units],
                          capture_output=True, text=True, timeout=120, cwd=root)


def test_units_pass_systemd_analyze_verify_without_a_warning(analyze: str, unit_root: Path) -> None:
    res = verify(analyze, unit_root, *UNITS)
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip() == "", f"systemd-analyze verify warned:\n{res.stderr}"


def test_verify_catches_a_typo_in_a_unit(analyze: str, tmp_path: Path) -> None:
    """The check above can fail: verify exits 0 here, but says what is wrong on stderr."""
    text = (UNIT_DIR / "pchps-daemon.service").read_text()
    broken = text.replace("ProtectHome=yes", "ProtectHomme=yes").replace("AF_CAN AF_UNIX", "AF_CANN AF_UNIX")
    assert broken != text
    root = make_root(tmp_path, {"pchps-daemon.service": broken})
    res = verify(analyze, root, "pchps-daemon.service")
    assert "ProtectHomme" in res.stderr
    assert "AF_CANN" in res.stderr


def security(analyze: str, root: Path, unit: str) -> tuple[float, dict[str, bool]]:
    cmd = [analyze, "security", "--offline=true", f"--root={root}", "--no-pager"]
    text = subprocess.run([*cmd, unit], capture_output=True, text=True, timeout=120, cwd=root)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", text.stdout)
    assert m, f"no overall exposure in:\n{text.stdout[-2000:]}\n{text.stderr}"
    js = subprocess.run([*cmd, "--json=short", unit], capture_output=True, text=True, timeout=120, cwd=root)
    items = {i["json_field"]: bool(i["set"]) for i in json.loads(js.stdout)}
    return float(m.group(1)), items


@pytest.mark.parametrize("unit", UNITS)
def test_security_exposure_is_ok(analyze: str, unit_root: Path, unit: str) -> None:
    exposure, items = security(analyze, unit_root, unit)
    assert exposure <= EXPOSURE_BUDGET, f"{unit}: exposure {exposure} > {EXPOSURE_BUDGET}"
    must = ["NoNewPrivileges", "ProtectSystem", "ProtectHome", "PrivateTmp", "PrivateDevices",
            "ProtectKernelTunables", "ProtectKernelModules", "ProtectControlGroups", "MemoryDenyWriteExecute",
            "RestrictAddressFamilies_AF_INET_INET6", "RestrictAddressFamilies_AF_PACKET", "AmbientCapabilities",
            "CapabilityBoundingSet_CAP_SYS_ADMIN", "CapabilityBoundingSet_CAP_NET_ADMIN",
            "CapabilityBoundingSet_CAP_SYS_NICE_RESOURCE", "CapabilityBoundingSet_CAP_SYS_RAWIO",
            "UserOrDynamicUser", "SystemCallArchitectures", "SystemCallFilter_privileged"]
    missing = [k for k in must if not items.get(k)]
    assert not missing, f"{unit}: hardening not set: {missing}"
    # Settings a CAN daemon must not have: a private network namespace has no can0.
    assert items["PrivateNetwork"] is False


def test_security_rating_reacts_to_a_weaker_unit(analyze: str, tmp_path: Path, unit_root: Path) -> None:
    """Dropping the hardening block raises the exposure: the rating above measures the unit, not a constant."""
    text = (UNIT_DIR / "pchps-daemon.service").read_text()
    weak = text.split("# Hardening.")[0] + "\n[Install]\nWantedBy=multi-user.target\n"
    root = make_root(tmp_path, {"pchps-daemon.service": weak})
    weak_exposure, _ = security(analyze, root, "pchps-daemon.service")
    exposure, _ = security(analyze, unit_root, "pchps-daemon.service")
    assert weak_exposure > exposure + 3.0


# -- what the issue asks of the daemon unit, and consistency with the program ---------------------------


@pytest.fixture(scope="module")
def daemon_unit() -> dict[str, list[tuple[str, str]]]:
    return parse_unit(UNIT_DIR / "pchps-daemon.service")


@pytest.fixture(scope="module")
def press_unit() -> dict[str, list[tuple[str, str]]]:
    return parse_unit(UNIT_DIR / "pchps-virtual-press.service")


def test_daemon_unit_lifecycle(daemon_unit: dict[str, list[tuple[str, str]]]) -> None:
    s = "Service"
    assert one(daemon_unit, s, "Type") == "notify"
    assert re.fullmatch(r"\d+(ms|s)", one(daemon_unit, s, "WatchdogSec"))
    assert one(daemon_unit, s, "Restart") == "on-failure"
    assert int(one(daemon_unit, "Unit", "StartLimitBurst")) >= 1
    assert re.fullmatch(r"\d+s?", one(daemon_unit, "Unit", "StartLimitIntervalSec"))
    assert one(daemon_unit, s, "User") == one(daemon_unit, s, "Group") == "pchps"
    assert one(daemon_unit, s, "RuntimeDirectory") == "pchps"
    assert one(daemon_unit, s, "StateDirectory") == "pchps"


def test_daemon_unit_fits_a_can_daemon(daemon_unit: dict[str, list[tuple[str, str]]]) -> None:
    s = "Service"
    assert set(one(daemon_unit, s, "RestrictAddressFamilies").split()) == {"AF_CAN", "AF_UNIX", "AF_NETLINK"}
    assert one(daemon_unit, s, "CapabilityBoundingSet") == ""  # no capability at all
    assert one(daemon_unit, s, "AmbientCapabilities") == ""
    for key in ("NoNewPrivileges", "ProtectHome", "PrivateTmp"):
        assert one(daemon_unit, s, key) == "yes", key
    assert one(daemon_unit, s, "ProtectSystem") == "strict"
    assert not values(daemon_unit, s, "PrivateNetwork"), "PrivateNetwork= would hide the CAN interface"
    # SCHED_FIFO for the loop thread without CAP_SYS_NICE: an RLIMIT_RTPRIO, and real-time not restricted.
    assert int(one(daemon_unit, s, "LimitRTPRIO")) >= 1
    assert values(daemon_unit, s, "RestrictRealtime") in ([], ["no"])
    assert not values(daemon_unit, s, "CPUSchedulingPolicy"), "only the loop thread should run real-time"


def test_daemon_may_hold_the_cpu_wakeup_latency_request(daemon_unit: dict[str, list[tuple[str, str]]]) -> None:
    """The PM QoS device the loop holds (scheduler.CPU_LATENCY_DEVICE) reaches the service: bound into its
    private /dev, allowed by the device policy, and writable by its group through the shipped udev rule."""
    from pchps_daemon.runtime.scheduler import CPU_LATENCY_DEVICE

    s = "Service"
    assert one(daemon_unit, s, "PrivateDevices") == "yes"
    assert f"-{CPU_LATENCY_DEVICE}" in values(daemon_unit, s, "BindPaths")  # "-": a kernel without it still starts
    assert f"{CPU_LATENCY_DEVICE} w" in values(daemon_unit, s, "DeviceAllow")
    rule = (UNIT_DIR / "udev" / "60-pchps-cpu-latency.rules").read_text()
    lines = [ln for ln in rule.splitlines() if ln.strip() and not ln.startswith("#")]
    assert len(lines) == 1
    keys = dict(re.findall(r'(\w+)==?"([^"]*)"', lines[0]))
    assert keys["KERNEL"] == Path(CPU_LATENCY_DEVICE).name and keys["SUBSYSTEM"] == "misc"
    assert keys["GROUP"] == one(daemon_unit, s, "Group") and keys["MODE"] == "0660"


def _exec_argv(unit: dict[str, list[tuple[str, str]]]) -> list[str]:
    return shlex.split(one(unit, "Service", "ExecStart"))


def test_daemon_execstart_parses_with_the_pchps_cli(daemon_unit: dict[str, list[tuple[str, str]]]) -> None:
    from pchps_daemon.cli import main as cli_main

    argv = _exec_argv(daemon_unit)
    assert Path(argv[0]).name == "pchps"
    args = cli_main.build_parser().parse_args(argv[1:])
    assert args.command == "run"
    assert not getattr(args, "simulate", False), "the production unit must not simulate the press"
    assert args.config and args.config.startswith("/etc/")


def test_press_execstart_parses_and_uses_the_bound_interface(
        press_unit: dict[str, list[tuple[str, str]]]) -> None:
    from pchps_daemon.virtual_press.main import build_parser

    argv = _exec_argv(press_unit)
    assert Path(argv[0]).name == "pchps-virtual-press"
    args = build_parser().parse_args(argv[1:])
    assert args.interface == "socketcan"
    bound = one(press_unit, "Unit", "BindsTo")
    assert bound == f"sys-subsystem-net-devices-{args.channel}.device"
    assert "pchps-daemon.service" in one(press_unit, "Unit", "Before").split()


def test_daemon_binds_to_the_configured_default_channel_kind(daemon_unit: dict[str, list[tuple[str, str]]]) -> None:
    from pchps_daemon.settings import DaemonConfig

    bound = one(daemon_unit, "Unit", "BindsTo")
    m = re.fullmatch(r"sys-subsystem-net-devices-(\w+)\.device", bound)
    assert m, bound
    assert m.group(1) == DaemonConfig().bus.channel
    assert bound in one(daemon_unit, "Unit", "After").split()


# -- networkd, sysusers, tmpfiles ---------------------------------------------------------------------


def _networkd_keys() -> set[str]:
    for p in (Path("/usr/lib/systemd/systemd-networkd"), Path("/lib/systemd/systemd-networkd")):
        if p.exists():
            return {m.decode() for m in re.findall(rb"[A-Z][A-Za-z0-9]*\.[A-Z][A-Za-z0-9]*", p.read_bytes())}
    pytest.skip("systemd-networkd is not installed here (Debian package systemd)")


@pytest.mark.parametrize("name", ["80-vcan0.netdev", "80-vcan0.network", "80-can0.network"])
def test_networkd_files_use_only_known_keys(name: str) -> None:
    known = _networkd_keys()
    assert "CAN.BitRate" in known and "NetDev.Kind" in known, "networkd's key table not found in the binary"
    parsed = parse_unit(NETWORKD / name)
    unknown = [f"{sec}.{k}" for sec, items in parsed.items() for k, _ in items if f"{sec}.{k}" not in known]
    assert not unknown, f"{name}: keys systemd-networkd does not know: {unknown}"


def test_networkd_brings_up_the_interfaces_the_units_bind_to(
        daemon_unit: dict[str, list[tuple[str, str]]], press_unit: dict[str, list[tuple[str, str]]]) -> None:
    netdev = parse_unit(NETWORKD / "80-vcan0.netdev")
    assert one(netdev, "NetDev", "Kind") == "vcan"
    for unit, fname in ((press_unit, "80-vcan0.network"), (daemon_unit, "80-can0.network")):
        net = parse_unit(NETWORKD / fname)
        name = one(net, "Match", "Name")
        assert one(unit, "Unit", "BindsTo") == f"sys-subsystem-net-devices-{name}.device"
        assert one(net, "Link", "ActivationPolicy") == "up"
    assert one(netdev, "NetDev", "Name") == one(parse_unit(NETWORKD / "80-vcan0.network"), "Match", "Name")


def test_can0_bitrate_is_the_dbc_and_config_bitrate() -> None:
    from pchps_daemon.settings import DaemonConfig

    net = parse_unit(NETWORKD / "80-can0.network")
    bitrate = int(one(net, "CAN", "BitRate"))
    dbc = (REPO / "dbc" / "pchps.dbc").read_text()
    m = re.search(r'BA_ "Baudrate" (\d+);', dbc)
    assert m, "dbc/pchps.dbc has no Baudrate attribute"
    assert bitrate == int(m.group(1)) == DaemonConfig().bus.bitrate
    sp = one(net, "CAN", "SamplePoint")
    assert re.fullmatch(r"\d+(\.\d+)?%", sp) and 50.0 <= float(sp[:-1]) <= 95.0


def test_sysusers_creates_the_units_user(daemon_unit: dict[str, list[tuple[str, str]]]) -> None:
    lines = [ln for ln in (UNIT_DIR / "sysusers.d" / "pchps.conf").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    fields = [shlex.split(ln) for ln in lines]
    users = {f[1]: f for f in fields if f[0] == "u"}
    user = one(daemon_unit, "Service", "User")
    assert user in users, f"sysusers.d/pchps.conf does not create {user}"
    assert users[user][4] == "/var/lib/" + one(daemon_unit, "Service", "StateDirectory")


def test_sysusers_and_tmpfiles_parse_with_systemd(analyze: str, tmp_path: Path) -> None:
    """systemd-sysusers and systemd-tmpfiles read the files in a scratch root (--dry-run: nothing changes)."""
    sysusers, tmpfiles = shutil.which("systemd-sysusers"), shutil.which("systemd-tmpfiles")
    if not sysusers or not tmpfiles:
        pytest.skip("systemd-sysusers / systemd-tmpfiles not installed")
    (tmp_path / "etc").mkdir()
    res = subprocess.run([sysusers, f"--root={tmp_path}", "--dry-run",
                          str(UNIT_DIR / "sysusers.d" / "pchps.conf")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "pchps" in res.stdout + res.stderr
    (tmp_path / "etc" / "group").write_text("root:x:0:\npchps:x:990:\n")
    (tmp_path / "etc" / "passwd").write_text("root:x:0:0::/root:/bin/sh\n")
    res = subprocess.run([tmpfiles, f"--root={tmp_path}", "--create", str(UNIT_DIR / "tmpfiles.d" / "pchps.conf")],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip() == "", res.stderr
    assert (tmp_path / "etc" / "pchps").is_dir()
