#!/usr/bin/env python3
"""Run the hardware-in-the-loop suite (`pytest -m hil tests/hil`) on a real kernel SocketCAN stack.

If this kernel has SocketCAN and vcan0 exists or can be created, the suite runs here. Otherwise (the
development and CI machines: no CAN in their kernel) it boots a throwaway QEMU VM with Debian's kernel
(tools/vm/pchps_vm.py), which sees this machine's root read-only, creates vcan0 and runs the same
command there with the same venv; its output is streamed and its exit code returned.

    .venv/bin/python tools/run_hil.py [--vm | --native] [--pytest-args "-k smoke -x"] [-- PYTEST ARGS]

Exit code: the suite's; 125 when the VM could not be prepared or did not report one.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import socket
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools" / "vm"))

import pchps_vm  # noqa: E402  (tools/ is not a package)

CHANNEL = "vcan0"
# Makes tests/hil/conftest.py fail, not skip, when vcan0 is missing: a HIL run that skipped
# everything must not look green.
REQUIRE_ENV = {"PCHPS_HIL_REQUIRE_VCAN": "1"}


def venv_python() -> str:
    candidate = REPO / ".venv" / "bin" / "python"
    return str(candidate) if candidate.exists() else sys.executable


def suite_command(extra: list[str]) -> list[str]:
    return [venv_python(), "-m", "pytest", "-m", "hil", "tests/hil", *extra]


def native_vcan() -> tuple[bool, str, bool]:
    """(usable, why not, created by us): AF_CAN sockets work and vcan0 is (made) up here."""
    if not hasattr(socket, "AF_CAN"):
        return False, "this Python has no AF_CAN", False
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return False, f"the kernel refuses AF_CAN sockets ({exc.strerror})", False
    created = False
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        res = subprocess.run(["ip", "link", "add", "dev", CHANNEL, "type", "vcan"], capture_output=True, text=True)
        if res.returncode != 0:
            return False, f"cannot create {CHANNEL}: {res.stderr.strip()}", False
        created = True
    res = subprocess.run(["ip", "link", "set", "up", CHANNEL], capture_output=True, text=True)
    if res.returncode != 0:
        if created:
            subprocess.run(["ip", "link", "del", CHANNEL], check=False)
        return False, f"cannot bring {CHANNEL} up: {res.stderr.strip()}", False
    return True, "", created


def run_native(extra: list[str]) -> int:
    if os.geteuid() == 0 and not shutil.which("cansend"):
        pchps_vm.apt_install(["can-utils"], required=False)
    cmd = suite_command(extra)
    print(f"run_hil: native SocketCAN, running {shlex.join(cmd)}", file=sys.stderr, flush=True)
    return subprocess.run(cmd, cwd=REPO, env={**os.environ, **REQUIRE_ENV}).returncode


def run_vm(extra: list[str], args: argparse.Namespace) -> int:
    cmd = suite_command(extra)
    print(f"run_hil: running {shlex.join(cmd)} in the VM", file=sys.stderr, flush=True)
    env = dict(REQUIRE_ENV)
    for name in ("CI", "PYTEST_ADDOPTS"):
        if name in os.environ:
            env[name] = os.environ[name]
    # The guest's two real-time processes need most of the host's CPU under software emulation: run QEMU
    # ahead of other work on a shared host (no effect on an idle CI machine). PCHPS_VM_NICE overrides.
    if "PCHPS_VM_NICE" not in os.environ and os.geteuid() == 0:
        os.environ["PCHPS_VM_NICE"] = str(args.nice)
    try:
        res = pchps_vm.run_in_vm(
            cmd, cwd=REPO, env=env, timeout=args.timeout, memory_mib=args.memory, smp=args.smp
        )
    except (pchps_vm.VMError, subprocess.CalledProcessError) as exc:
        print(f"run_hil: VM ERROR: {exc}", file=sys.stderr, flush=True)
        return pchps_vm.EXIT_VM_ERROR
    boot = f"{res.boot_seconds:.1f} s to init" if res.boot_seconds is not None else "boot time unknown"
    print(f"run_hil: VM run took {res.total_seconds:.1f} s ({boot}); suite exit code {res.exit_code}",
          file=sys.stderr, flush=True)
    return res.exit_code


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Run the HIL suite on a real SocketCAN vcan0 (natively or in a VM).")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--vm", action="store_true", help="always use the VM, even if vcan works here")
    where.add_argument("--native", action="store_true", help="never use the VM; fail if vcan does not work here")
    p.add_argument("--pytest-args", default="", help="extra pytest arguments, one shell-quoted string")
    p.add_argument("--prepare", action="store_true", help="only install the VM's tools and build its cache")
    p.add_argument("--timeout", type=float, default=float(os.environ.get("PCHPS_VM_TIMEOUT", 900)),
                   help="VM wall-clock limit in seconds (default 900, env PCHPS_VM_TIMEOUT)")
    p.add_argument("--memory", type=int, default=2048, help="VM memory in MiB (default 2048)")
    p.add_argument("--smp", type=int, default=2, help="VM vCPUs (default 2)")
    p.add_argument("--nice", type=int, default=-10, help="host nice value of QEMU when run as root (default -10)")
    p.add_argument("pytest", nargs=argparse.REMAINDER, help="-- further pytest arguments")
    args = p.parse_args(argv)
    extra = shlex.split(args.pytest_args) + (args.pytest[1:] if args.pytest[:1] == ["--"] else args.pytest)

    if args.prepare:
        try:
            image = pchps_vm.prepare()
        except (pchps_vm.VMError, subprocess.CalledProcessError) as exc:
            print(f"run_hil: VM ERROR: {exc}", file=sys.stderr)
            return pchps_vm.EXIT_VM_ERROR
        print(f"run_hil: VM ready (kernel {image.kernel_version}, cache {image.kernel.parent})", file=sys.stderr)
        return 0

    if not args.vm:
        ok, why, created = native_vcan()
        if ok:
            try:
                return run_native(extra)
            finally:
                if created:
                    subprocess.run(["ip", "link", "del", CHANNEL], check=False)
        if args.native:
            print(f"run_hil: no native vcan: {why}", file=sys.stderr)
            return pchps_vm.EXIT_VM_ERROR
        print(f"run_hil: no native vcan ({why}); using the VM", file=sys.stderr, flush=True)
    return run_vm(extra, args)


if __name__ == "__main__":
    sys.exit(main())
