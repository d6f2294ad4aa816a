"""The executed instruction stream of one call, from the Cortex-M4 image under QEMU's GDB stub.

In: the M4 image (`fcnn_m4.elf`) and a function name. Out: `CallTrace`, every instruction the call
executed, in order, with the core registers r0..r15 before it (what the cycle model needs to tell a
load from flash from one from RAM). QEMU runs with `-icount shift=0` and waits for the debugger; a
breakpoint stops the first call of the function, then the call is single-stepped until it returns to
its caller. QEMU 7.2 on Debian has no TCG plugins, and its `-d exec` log gives translation blocks, not
registers: single-stepping through the GDB remote protocol (a few hundred lines of protocol, written
here against the GDB manual's "Remote Protocol" appendix) gives both.
"""

from __future__ import annotations

import contextlib
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from toolchain.deploy import firmware
from toolchain.errors import ToolchainError

_MAX_STEPS = 200_000


@dataclass(frozen=True)
class CallTrace:
    function: str
    pcs: tuple[int, ...]                     # address of each executed instruction
    regs: tuple[tuple[int, ...], ...]        # r0..r15 before it
    return_to: int                           # the caller's address the call returned to

    def __len__(self) -> int:
        return len(self.pcs)


class _Remote:
    """The few GDB remote-protocol packets the trace needs, over a Unix socket."""

    def __init__(self, path: Path, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        while True:
            try:
                self.sock.connect(str(path))
                break
            except (FileNotFoundError, ConnectionRefusedError):
                if time.monotonic() > deadline:
                    raise ToolchainError(f"QEMU's GDB stub did not open {path} within {timeout_s:g} s") from None
                time.sleep(0.02)
        self.sock.settimeout(timeout_s)
        self.buf = b""

    def close(self) -> None:
        self.sock.close()

    def _read(self) -> bytes:
        chunk = self.sock.recv(65536)
        if not chunk:
            raise ToolchainError("QEMU's GDB stub closed the connection")
        return chunk

    def command(self, payload: str) -> str:
        data = payload.encode()
        self.sock.sendall(b"$" + data + b"#" + f"{sum(data) & 0xFF:02x}".encode())
        while True:
            start = self.buf.find(b"$")
            end = self.buf.find(b"#", start + 1) if start >= 0 else -1
            if start >= 0 and end >= 0 and len(self.buf) >= end + 3:
                packet = self.buf[start + 1:end]
                self.buf = self.buf[end + 3:]
                self.sock.sendall(b"+")
                return _expand(packet.decode())
            self.buf += self._read()

    def registers(self) -> tuple[int, ...]:
        """r0..r15 (each 8 hex digits, little-endian, at the start of the 'g' reply)."""
        g = self.command("g")
        if len(g) < 128:
            raise ToolchainError(f"unexpected register reply from QEMU: {g[:40]!r}")
        return tuple(int.from_bytes(bytes.fromhex(g[8 * i:8 * i + 8]), "little") for i in range(16))

    def stop_reply(self, reply: str) -> None:
        if not reply.startswith(("T", "S")):
            raise ToolchainError(f"QEMU stopped with {reply[:40]!r}, not a trap (did the program end first?)")


def _expand(packet: str) -> str:
    """Undo the protocol's run-length encoding ('X*n': X then n - 29 more copies)."""
    if "*" not in packet:
        return packet
    out: list[str] = []
    i = 0
    while i < len(packet):
        if packet[i] == "*" and out:
            out.append(out[-1] * (ord(packet[i + 1]) - 29))
            i += 2
        else:
            out.append(packet[i])
            i += 1
    return "".join(out)


def _symbols(elf: Path, *flags: str) -> list[list[str]]:
    nm = shutil.which("arm-none-eabi-nm")
    if nm is None:
        raise ToolchainError("arm-none-eabi-nm not found (apt-get install binutils-arm-none-eabi)")
    out = subprocess.run([nm, *flags, str(elf)], capture_output=True, text=True, check=True).stdout
    return [line.split() for line in out.splitlines()]


def symbol_address(elf: Path, name: str) -> int:
    for parts in _symbols(elf):
        if len(parts) == 3 and parts[2] == name:
            return int(parts[0], 16) & ~1
    raise ToolchainError(f"{elf}: no symbol {name}")


def function_spans(elf: Path) -> list[tuple[int, int, str]]:
    """(start, bytes, name) of every function of the image that has a size, by address."""
    return sorted((int(p[0], 16) & ~1, int(p[1], 16), p[3]) for p in _symbols(elf, "-S")
                  if len(p) == 4 and p[2] in ("t", "T"))


@contextlib.contextmanager
def _qemu(elf: Path) -> Iterator[_Remote]:
    if not firmware.qemu_available():
        raise ToolchainError(f"{firmware.QEMU} not found (apt-get install qemu-system-arm)")
    with tempfile.TemporaryDirectory(prefix="m4-trace-") as tmp:
        sock = Path(tmp) / "gdb.sock"
        proc = subprocess.Popen([firmware.QEMU, *firmware.QEMU_ARGS, "-kernel", str(elf),
                                 "-gdb", f"unix:{sock},server=on,wait=off", "-S"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        remote = None
        try:
            remote = _Remote(sock)
            yield remote
        finally:
            if remote is not None:
                with contextlib.suppress(OSError):
                    remote.sock.sendall(b"$k#6b")
                remote.close()
            proc.kill()
            proc.wait()


def trace_call(elf: Path, function: str) -> CallTrace:
    """Single-step the first call of `function` in `elf` from its entry until it returns."""
    entry = symbol_address(elf, function)
    with _qemu(elf) as gdb:
        if gdb.command(f"Z1,{entry:x},2") != "OK":
            raise ToolchainError(f"QEMU refused a breakpoint at {function} (0x{entry:x})")
        gdb.stop_reply(gdb.command("c"))
        regs = gdb.registers()
        if regs[15] != entry:
            raise ToolchainError(f"stopped at 0x{regs[15]:x}, not at {function} (0x{entry:x})")
        gdb.command(f"z1,{entry:x},2")
        return_to = regs[14] & ~1
        pcs: list[int] = []
        states: list[tuple[int, ...]] = []
        while regs[15] != return_to:
            pcs.append(regs[15])
            states.append(regs)
            if len(pcs) > _MAX_STEPS:
                raise ToolchainError(f"{function} did not return within {_MAX_STEPS} instructions")
            gdb.stop_reply(gdb.command("s"))
            regs = gdb.registers()
    return CallTrace(function, tuple(pcs), tuple(states), return_to)
