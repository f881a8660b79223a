#!/usr/bin/env python3
"""Run one command inside a throwaway QEMU VM that has a real kernel SocketCAN stack (vcan0 up).

Why: the development and CI machines run a kernel without CAN, so `ip link add vcan0 type vcan` fails
and AF_CAN sockets are refused. The VM boots Debian's own kernel (which ships vcan, can, can-raw and
can-bcm as modules) under software emulation (TCG: nested KVM hangs on these machines), with a tiny
busybox initramfs that shares the host's root read-only over virtio-9p with a tmpfs overlay on top.
The guest therefore sees the very same repository, venv and Python as the host, and nothing it writes
reaches the host. There is no network device. The guest prints ``HIL-EXIT=<n>`` when the command ends
and powers off; the host returns ``n``.

Everything it needs is installed on first use (apt-get: qemu-system-x86, busybox-static; the kernel
package is fetched with ``apt-get download`` and unpacked with ``dpkg -x``) and cached under
``<repo>/.cache/vm`` (override with ``PCHPS_VM_CACHE``), so a fresh clone only needs root and the
Debian package mirror.

Usage::

    python tools/vm/pchps_vm.py [--timeout S] [--memory MiB] [--smp N] -- COMMAND [ARG...]
    python tools/vm/pchps_vm.py --prepare      # install and build the cache, do not boot

PCHPS_VM_CPU overrides QEMU's ``-cpu`` model (default ``max``; numpy needs at least x86-64-v2).
PCHPS_VM_NICE (default 0) runs QEMU at that nice value: under software emulation the guest's real-time
processes need most of the host's CPU, so on a host shared with other work a negative value (root only)
keeps the emulated CPU from stalling them.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import lzma
import os
import re
import selectors
import shlex
import shutil
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
INIT_SCRIPT = Path(__file__).resolve().with_name("init")
DEFAULT_CACHE = REPO / ".cache" / "vm"

# Modules the guest loads (dependencies are added from each module's .modinfo "depends=").
# virtio_pci brings the PCI transport for the 9p device; the rest is what the CAN tests use.
GUEST_MODULES = (
    "virtio_pci",
    "9pnet_virtio",
    "9p",
    "overlay",
    "can",
    "can-raw",
    "can-bcm",
    "can-gw",
    "vcan",
    "vxcan",
    # traffic control: a bitrate and priority by CAN ID on vcan0 (the bus-load test)
    "sch_tbf",
    "sch_prio",
    "cls_basic",
    "em_canid",
)

EXIT_MARKER = re.compile(r"^HIL-EXIT=(\S+)\s*$")
BOOT_MARKER = "pchps-vm: init started"
JOB_MARKER = "pchps-vm: vcan0 up, running job"
# Returned when the VM itself failed (no test result): distinct from pytest's 0..5.
EXIT_VM_ERROR = 125
# Bump when the initramfs layout changes so cached images are rebuilt.
BUILDER_VERSION = "2"

APT_ENV = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}


class VMError(RuntimeError):
    """The VM could not be prepared or did not report an exit code."""


def log(msg: str) -> None:
    print(f"pchps-vm: {msg}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------------- host setup

_apt_updated = False


def apt_update_once() -> None:
    """`apt-get update` at most once per process, and only when something must be installed."""
    global _apt_updated
    if _apt_updated:
        return
    log("apt-get update")
    subprocess.run(["apt-get", "update", "-qq"], check=True, env=APT_ENV, stdout=subprocess.DEVNULL)
    _apt_updated = True


def apt_install(packages: Sequence[str], *, required: bool = True) -> bool:
    """Install Debian packages (no recommends). Returns False on failure when not required."""
    if not shutil.which("apt-get"):
        if required:
            raise VMError(f"apt-get not found; install {' '.join(packages)} by hand")
        return False
    apt_update_once()
    log(f"apt-get install {' '.join(packages)}")
    res = subprocess.run(
        ["apt-get", "install", "-y", "-qq", "--no-install-recommends", *packages],
        env=APT_ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    if res.returncode != 0:
        if required:
            raise VMError(f"apt-get install {' '.join(packages)} failed:\n{res.stderr}")
        log(f"could not install {' '.join(packages)} (optional): {res.stderr.strip()[-300:]}")
        return False
    return True


def ensure_host_tools(*, want_can_utils: bool = True) -> None:
    """QEMU and a static busybox are required; can-utils and tc are optional (tests that use them skip)."""
    missing = []
    if not shutil.which("qemu-system-x86_64"):
        missing.append("qemu-system-x86")
    if not Path("/bin/busybox").exists() or not _is_static(Path("/bin/busybox")):
        missing.append("busybox-static")
    if missing:
        apt_install(missing)
    if want_can_utils and not shutil.which("cansend"):
        apt_install(["can-utils"], required=False)
    if want_can_utils and not shutil.which("tc"):
        apt_install(["iproute2"], required=False)  # tc: bitrate and priority on vcan0 in the bus-load test


def _is_static(path: Path) -> bool:
    """A dynamically linked ELF has a PT_INTERP program header; the initramfs has no libc."""
    with path.open("rb") as f:
        head = f.read(64)
        if head[:4] != b"\x7fELF" or head[4] != 2:
            return False
        phoff, = struct.unpack_from("<Q", head, 0x20)
        phentsize, phnum = struct.unpack_from("<HH", head, 0x36)
        f.seek(phoff)
        table = f.read(phentsize * phnum)
    return all(struct.unpack_from("<I", table, i * phentsize)[0] != 3 for i in range(phnum))


# ----------------------------------------------------------------------------------------- kernel


def kernel_package_name() -> str:
    """The versioned image that Debian's `linux-image-amd64` metapackage currently depends on."""
    for attempt in range(2):
        res = subprocess.run(
            ["apt-cache", "depends", "linux-image-amd64"], capture_output=True, text=True, env=APT_ENV
        )
        found = re.findall(r"Depends:\s*(linux-image-[0-9][^\s]*-amd64)\b", res.stdout)
        if found:
            return found[0]
        if attempt == 0:
            apt_update_once()
    raise VMError("apt-cache knows no linux-image-amd64; is a Debian mirror configured?")


def ensure_kernel_deb(cache: Path) -> Path:
    """The cached kernel .deb (downloaded once; any cached one is reused without asking apt)."""
    dl = cache / "deb"
    debs = sorted(dl.glob("linux-image-*-amd64_*.deb"))
    if debs:
        return debs[-1]
    name = kernel_package_name()
    dl.mkdir(parents=True, exist_ok=True)
    log(f"apt-get download {name}")
    subprocess.run(
        ["apt-get", "download", "-qq", "-o", "APT::Sandbox::User=root", name],
        cwd=dl,
        check=True,
        env=APT_ENV,
    )
    debs = sorted(dl.glob("linux-image-*-amd64_*.deb"))
    if not debs:
        raise VMError(f"apt-get download {name} produced no .deb in {dl}")
    return debs[-1]


# ----------------------------------------------------------------------------------------- modules


def modinfo(path: Path) -> dict[str, list[str]]:
    """The key=value strings of an ELF64 kernel module's .modinfo section (what depmod reads)."""
    data = path.read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise VMError(f"{path} is not a little-endian ELF64 module")
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)

    def section(i: int) -> tuple[int, int, int]:
        name, _typ, _flags, _addr, off, size = struct.unpack_from("<IIQQQQ", data, shoff + i * shentsize)
        return name, off, size

    _, stroff, _ = section(shstrndx)
    info: dict[str, list[str]] = {}
    for i in range(shnum):
        name, off, size = section(i)
        end = data.index(b"\0", stroff + name)
        if data[stroff + name : end] != b".modinfo":
            continue
        for item in data[off : off + size].split(b"\0"):
            if b"=" in item:
                k, v = item.decode("utf-8", "replace").split("=", 1)
                info.setdefault(k, []).append(v)
    return info


def module_load_order(moddir: Path, wanted: Iterable[str]) -> list[Path]:
    """Wanted modules plus their dependencies, each after everything it depends on.

    Uses modules.dep when the tree has one (an installed kernel); the unpacked package has none
    (depmod runs in its postinst), so otherwise each module's own "depends=" list is read.
    """
    index: dict[str, Path] = {}
    for ko in moddir.rglob("*.ko"):
        index[ko.stem.replace("-", "_")] = ko

    depfile = moddir / "modules.dep"
    deps_from_file: dict[str, list[str]] | None = None
    if depfile.exists():
        deps_from_file = {}
        for line in depfile.read_text().splitlines():
            mod, _, rest = line.partition(":")
            deps_from_file[Path(mod).name.removesuffix(".ko").replace("-", "_")] = [
                Path(d).name.removesuffix(".ko").replace("-", "_") for d in rest.split()
            ]

    def deps(key: str) -> list[str]:
        if deps_from_file is not None and key in deps_from_file:
            return deps_from_file[key]
        raw = modinfo(index[key]).get("depends", [""])[0]
        return [d.replace("-", "_") for d in raw.split(",") if d]

    order: list[str] = []
    state: dict[str, str] = {}

    def visit(key: str, chain: tuple[str, ...]) -> None:
        if state.get(key) == "done":
            return
        if state.get(key) == "visiting":
            raise VMError(f"module dependency cycle: {' -> '.join((*chain, key))}")
        if key not in index:
            raise VMError(f"module {key} (needed by {chain[-1] if chain else 'the guest'}) not in {moddir}")
        state[key] = "visiting"
        for d in deps(key):
            visit(d, (*chain, key))
        state[key] = "done"
        order.append(key)

    for w in wanted:
        visit(w.replace("-", "_"), ())
    return [index[k] for k in order]


# ----------------------------------------------------------------------------------------- initramfs


class Cpio:
    """Minimal writer for the newc cpio format the kernel unpacks as initramfs (no root needed)."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = []
        self._ino = 1

    def _entry(self, name: str, mode: int, data: bytes = b"", rdev: tuple[int, int] = (0, 0)) -> None:
        encoded = name.encode() + b"\0"
        fields = (self._ino, mode, 0, 0, 1, 0, len(data), 0, 0, rdev[0], rdev[1], len(encoded), 0)
        hdr = b"070701" + b"".join(b"%08X" % v for v in fields)
        self._ino += 1
        blob = hdr + encoded
        blob += b"\0" * (-len(blob) % 4)
        blob += data + b"\0" * (-len(data) % 4)
        self._chunks.append(blob)

    def dir(self, name: str) -> None:
        self._entry(name, 0o040755)

    def file(self, name: str, data: bytes, mode: int = 0o644) -> None:
        self._entry(name, 0o100000 | mode, data)

    def chardev(self, name: str, major: int, minor: int) -> None:
        self._entry(name, 0o020600, rdev=(major, minor))

    def getvalue(self) -> bytes:
        self._entry("TRAILER!!!", 0)
        return b"".join(self._chunks)


def extract_vmlinux(bzimage: bytes) -> bytes:
    """The ELF vmlinux inside an x86 bzImage (payload located by the boot protocol's setup header)."""
    setup_sects = bzimage[0x1F1] or 4
    payload_offset, payload_length = struct.unpack_from("<II", bzimage, 0x248)
    start = (setup_sects + 1) * 512 + payload_offset
    payload = bzimage[start : start + payload_length]
    if payload[:6] == b"\xfd7zXZ\x00":
        elf = lzma.LZMADecompressor(format=lzma.FORMAT_XZ).decompress(payload)
    elif payload[:2] == b"\x1f\x8b":
        elf = gzip.decompress(payload)
    else:
        raise VMError(f"unsupported bzImage payload compression (magic {payload[:6]!r})")
    if elf[:4] != b"\x7fELF":
        raise VMError("bzImage payload is not an ELF vmlinux")
    return elf


@dataclass(frozen=True)
class BootImage:
    kernel: Path
    initramfs: Path
    kernel_version: str


def ensure_boot_image(cache: Path) -> BootImage:
    """Kernel + initramfs in the cache, rebuilt only when the .deb, init script or module list change."""
    cache.mkdir(parents=True, exist_ok=True)
    # Self-ignoring cache: nothing under it shows up in `git status`, whatever .gitignore says.
    (cache / ".gitignore").write_text("*\n")
    deb = ensure_kernel_deb(cache)
    busybox = Path("/bin/busybox").read_bytes()
    init = INIT_SCRIPT.read_bytes()
    key = hashlib.sha256(
        b"\0".join(
            [BUILDER_VERSION.encode(), deb.name.encode(), init, hashlib.sha256(busybox).digest(),
             ",".join(GUEST_MODULES).encode()]
        )
    ).hexdigest()[:16]
    out = cache / f"image-{key}"
    if (out / "version").exists():
        return BootImage(out / "kernel", out / "initramfs.cpio", (out / "version").read_text().strip())

    log(f"building the boot image from {deb.name}")
    with tempfile.TemporaryDirectory(dir=cache, prefix="unpack-") as tmp:
        root = Path(tmp) / "root"
        subprocess.run(["dpkg", "-x", str(deb), str(root)], check=True)
        vmlinuz = sorted((root / "boot").glob("vmlinuz-*"))
        if not vmlinuz:
            raise VMError(f"{deb.name} has no /boot/vmlinuz-*")
        version = vmlinuz[-1].name.removeprefix("vmlinuz-")
        moddir = root / "lib" / "modules" / version
        modules = module_load_order(moddir, GUEST_MODULES)

        cpio = Cpio()
        for d in ("bin", "dev", "proc", "sys", "mnt", "lib", "lib/modules"):
            cpio.dir(d)
        cpio.chardev("dev/console", 5, 1)
        cpio.chardev("dev/null", 1, 3)
        cpio.file("bin/busybox", busybox, 0o755)
        cpio.file("init", init, 0o755)
        for ko in modules:
            cpio.file(f"lib/modules/{ko.name}", ko.read_bytes())
        cpio.file("modules.order", "".join(f"{ko.name}\n" for ko in modules).encode())

        staging = Path(tmp) / "image"
        staging.mkdir()
        config = (root / "boot" / f"config-{version}").read_text()
        if "CONFIG_PVH=y" in config:
            # QEMU boots an uncompressed PVH vmlinux directly; that skips the xz decompression the
            # bzImage stub would do under TCG (about 12 s of a 25 s boot here; 2 s in Python).
            (staging / "kernel").write_bytes(extract_vmlinux(vmlinuz[-1].read_bytes()))
        else:
            shutil.copy2(vmlinuz[-1], staging / "kernel")
        (staging / "initramfs.cpio").write_bytes(cpio.getvalue())
        (staging / "modules.order").write_text("".join(f"{ko.name}\n" for ko in modules))
        (staging / "version").write_text(version + "\n")  # written last: marks the image complete
        if out.exists():
            shutil.rmtree(out)
        staging.rename(out)
    for old in cache.glob("image-*"):
        if old != out:
            shutil.rmtree(old, ignore_errors=True)
    log(f"boot image ready: kernel {version}, modules {' '.join(p.name for p in modules)}")
    return BootImage(out / "kernel", out / "initramfs.cpio", version)


def cache_dir() -> Path:
    """$PCHPS_VM_CACHE, else <repo>/.cache/vm."""
    env = os.environ.get("PCHPS_VM_CACHE")
    return Path(env).resolve() if env else DEFAULT_CACHE


def prepare(cache: Path | None = None, *, want_can_utils: bool = True) -> BootImage:
    """Install the host tools and build (or reuse) the cached boot image."""
    ensure_host_tools(want_can_utils=want_can_utils)
    return ensure_boot_image(cache or cache_dir())


# ----------------------------------------------------------------------------------------- run


def write_job(path: Path, argv: Sequence[str], cwd: Path, env: dict[str, str]) -> None:
    """The shell script the guest runs in the chroot: fresh HOME/TMPDIR, the given env, then argv."""
    lines = ["#!/bin/sh", "# Written by tools/vm/pchps_vm.py for one guest run; deleted afterwards."]
    lines.append("mkdir -p /tmp/home")
    base = {
        "PATH": "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
        "HOME": "/tmp/home",
        "TMPDIR": "/tmp",
        "LANG": "C.UTF-8",
        "TERM": "dumb",
        "PYTHONUNBUFFERED": "1",
        "PYTHONDONTWRITEBYTECODE": "1",
        "PCHPS_IN_VM": "1",
    }
    base.update(env)
    lines.append("exec env -i " + " ".join(shlex.quote(f"{k}={v}") for k, v in base.items()) + " \\")
    lines.append(f"  /bin/sh -c {shlex.quote('cd ' + shlex.quote(str(cwd)) + ' && exec ' + shlex.join(argv))}")
    path.write_text("\n".join(lines) + "\n")


def qemu_command(image: BootImage, job: Path, *, memory_mib: int, smp: int) -> list[str]:
    append = " ".join(
        [
            "console=ttyS0",
            "rdinit=/init",
            "quiet",
            "loglevel=3",
            "panic=-1",  # reboot at once on a kernel panic; -no-reboot turns that into a QEMU exit
            "random.trust_cpu=on",
            "mitigations=off",  # nothing to protect in a throwaway guest; TCG runs faster without
            f"pchps_job={job}",
        ]
    )
    return [
        "qemu-system-x86_64",
        "-accel", "tcg,thread=multi",  # never KVM: nested KVM hangs on these hosts
        "-machine", "pc",
        "-cpu", os.environ.get("PCHPS_VM_CPU", "max"),
        "-smp", str(smp),
        "-m", f"{memory_mib}M",
        "-nodefaults",
        "-no-user-config",
        "-display", "none",
        "-nic", "none",
        "-no-reboot",
        "-chardev", "stdio,id=console,signal=off",
        "-serial", "chardev:console",
        "-kernel", str(image.kernel),
        "-initrd", str(image.initramfs),
        "-append", append,
        "-fsdev", "local,id=hostroot,path=/,security_model=none,readonly=on,multidevs=remap",
        "-device", "virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot",
    ]  # fmt: skip


@dataclass
class RunResult:
    exit_code: int
    boot_seconds: float | None
    total_seconds: float


def run_in_vm(
    argv: Sequence[str],
    *,
    cwd: Path = REPO,
    env: dict[str, str] | None = None,
    timeout: float = 900.0,
    boot_timeout: float = 180.0,
    memory_mib: int = 2048,
    smp: int = 2,
    cache: Path | None = None,
    out: object = None,
) -> RunResult:
    """Boot the VM, run argv in cwd inside it with vcan0 up, stream its console, return its exit code.

    Raises VMError if the guest does not boot within boot_timeout, does not finish within timeout
    (measured from the QEMU start), or exits without reporting an exit code.
    """
    stream = out if out is not None else sys.stdout
    cache = cache or cache_dir()
    image = prepare(cache)
    jobs = cache / "jobs"
    jobs.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix="job-", suffix=".sh", dir=jobs)
    os.close(fd)
    job = Path(name)
    try:
        write_job(job, argv, cwd, env or {})
        cmd = qemu_command(image, job, memory_mib=memory_mib, smp=smp)
        log(f"booting kernel {image.kernel_version} under TCG ({smp} vCPU, {memory_mib} MiB, no network)")
        return _supervise(cmd, stream, timeout=timeout, boot_timeout=boot_timeout)
    finally:
        job.unlink(missing_ok=True)


def _supervise(cmd: list[str], stream: object, *, timeout: float, boot_timeout: float) -> RunResult:
    t0 = time.monotonic()
    nice = int(os.environ.get("PCHPS_VM_NICE", "0"))
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            preexec_fn=(lambda: os.nice(nice)) if nice else None)
    assert proc.stdout is not None
    os.set_blocking(proc.stdout.fileno(), False)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    buf = b""
    tail: list[str] = []
    boot_at: float | None = None
    exit_value: str | None = None
    write = stream.write  # type: ignore[attr-defined]
    flush = stream.flush  # type: ignore[attr-defined]

    def handle(line: str) -> None:
        nonlocal boot_at, exit_value
        line = line.rstrip("\r")
        m = EXIT_MARKER.match(line)
        if m:
            exit_value = m.group(1)
        if boot_at is None and line.startswith(BOOT_MARKER):
            boot_at = time.monotonic() - t0
        if line.startswith(JOB_MARKER) and boot_at is not None:
            log(f"guest up after {time.monotonic() - t0:.1f} s (init started at {boot_at:.1f} s)")
        tail.append(line)
        del tail[:-40]
        write(line + "\n")
        flush()

    try:
        while True:
            now = time.monotonic() - t0
            if boot_at is None and now > boot_timeout:
                raise VMError(f"guest did not boot within {boot_timeout:.0f} s (no '{BOOT_MARKER}' line)")
            if now > timeout:
                raise VMError(f"guest did not finish within {timeout:.0f} s: killed (hung test or guest?)")
            if not sel.select(timeout=0.5):
                if proc.poll() is not None:
                    break
                continue
            chunk = proc.stdout.read()
            if chunk is None:
                continue
            if chunk == b"":
                break
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for raw in lines:
                handle(raw.decode("utf-8", "replace"))
        if buf:
            handle(buf.decode("utf-8", "replace"))
        rc = proc.wait(timeout=30)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    finally:
        sel.close()
    total = time.monotonic() - t0
    if exit_value is None:
        raise VMError(
            f"guest exited (QEMU status {rc}) after {total:.1f} s without printing HIL-EXIT=; last lines:\n"
            + "\n".join(tail[-15:])
        )
    if not exit_value.isdigit():
        raise VMError(f"guest init failed ({exit_value}); see the console output above")
    log(f"guest finished in {total:.1f} s, exit code {exit_value}")
    return RunResult(int(exit_value), boot_at, total)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--prepare", action="store_true", help="install tools and build the cache, do not boot")
    p.add_argument("--timeout", type=float, default=float(os.environ.get("PCHPS_VM_TIMEOUT", 900)))
    p.add_argument("--memory", type=int, default=2048, help="guest memory in MiB (default 2048)")
    p.add_argument("--smp", type=int, default=2, help="guest vCPUs (default 2)")
    p.add_argument("--cwd", type=Path, default=Path.cwd(), help="directory to run the command in")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARG...]")
    args = p.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    try:
        if args.prepare:
            image = prepare()
            print(f"kernel {image.kernel_version}: {image.kernel}\ninitramfs: {image.initramfs}")
            return 0
        if not command:
            p.error("give a command after --")
        res = run_in_vm(command, cwd=args.cwd.resolve(), timeout=args.timeout, memory_mib=args.memory,
                        smp=args.smp)
        return res.exit_code
    except (VMError, subprocess.CalledProcessError) as exc:
        log(f"ERROR: {exc}")
        return EXIT_VM_ERROR


if __name__ == "__main__":
    sys.exit(main())
