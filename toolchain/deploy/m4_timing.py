"""Cortex-M4 cycles of an executed instruction stream, from the core's documented timings.

In: the image's disassembly (`arm-none-eabi-objdump -d`) and a `CallTrace` (every executed instruction
with the registers before it). Out: `CycleEstimate`: cycles, per mnemonic, per memory model.

Source of every number: ARM Cortex-M4 Technical Reference Manual r0p1 (ARM DDI 0439B), Table 3-1
"Cortex-M4 instruction set summary" (integer, DSP, load/store, branch) and Table 7-1 "FPU instruction
set" (the FPv4-SP unit), with section 3.3.2 "Load/store timings". In those tables N is the number of
registers a multiple load or store transfers and P "the number of cycles required for a pipeline refill
... 1 to 3 depending on the alignment and width of the target instruction, and whether the processor
manages to speculate the address early". The rules this model applies where the TRM gives a range:
- P = 1 for a branch target that is a 16-bit instruction or a word-aligned 32-bit one, 2 for a 32-bit
  target at a halfword address (two fetches), and 1 more when the target comes from a register or from
  memory (BX, BLX Rm, POP/LDM/LDR into PC), which the core cannot speculate: taken branches cost 2-4.
- 3.3.2: "load-store instructions take two cycles for the first access and one cycle for each additional
  access" and "STR Rx,[Ry,#imm] is always one cycle": a single LDR/STR (B, H, SB, SH) costs 2, or 1
  straight after another single load or store unless its address register is the one the previous load
  wrote; a store with an immediate offset costs 1. LDRD/STRD, LDM/STM, PUSH/POP, VLDM/VSTM/VPUSH/VPOP
  cost 1 + N (N words). VLDR and VSTR cost 2 (Table 7-1), not pipelined.
- FPU instructions cost their Table 7-1 cycles (VFMA/VMLA 3, VDIV/VSQRT 14, most others 1), issue to
  issue; the in-order core stalls on nothing else in this model.
- Conditional instructions cost the same whether or not they execute; IT costs 1 (the TRM says it "can
  be folded": this model does not fold).
- Memory: `MemoryModel.flash_wait_states` cycles are added to every data beat read from the flash
  region (below 0x2000_0000 on the mps2-an386 map the image links to), 0 = the TRM's zero-wait-state
  ideal. Instruction fetches are taken as hidden by the prefetch buffer (an STM32F4's ART accelerator
  is meant to hide them); data reads are what the weights in flash cost.
"""

from __future__ import annotations

import bisect
import functools
import re
import shutil
import subprocess
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from toolchain.deploy.m4_trace import CallTrace
from toolchain.errors import ToolchainError

FLASH_END = 0x2000_0000  # mps2-an386 (targets/cortex-m4/mps2_an386.ld): code and constants below, RAM above
STM32F4_WAIT_STATES = 5  # RM0090 Table 10: 150 < HCLK <= 168 MHz at 2.7-3.6 V needs 5 wait states

_REG = {**{f"r{i}": i for i in range(16)}, "sb": 9, "sl": 10, "fp": 11, "ip": 12, "sp": 13, "lr": 14, "pc": 15}

# Base cycles, by mnemonic without condition code, width suffix or S flag (Table 3-1, Table 7-1).
_ONE_CYCLE = {
    "mov", "mvn", "add", "adc", "sub", "sbc", "rsb", "addw", "subw", "adr", "cmp", "cmn", "tst", "teq",
    "and", "orr", "eor", "bic", "orn", "lsl", "lsr", "asr", "ror", "rrx", "clz", "mul", "smull", "umull",
    "smlal", "umlal", "smlad", "smladx", "smlsd", "smuad", "smusd", "smmla", "smmul", "smmls", "smlabb",
    "smlabt", "smlatb", "smlatt", "smulbb", "smultb", "smulbt", "smultt", "ssat", "usat", "ssat16",
    "usat16", "qadd", "qsub", "qadd16", "qsub16", "sadd16", "ssub16", "uadd16", "usub16", "sel", "pkhbt",
    "pkhtb", "sxtb", "sxth", "uxtb", "uxth", "sxtb16", "uxtb16", "sxtab", "sxtah", "uxtab", "uxtah",
    "sxtab16", "uxtab16", "bfi", "bfc", "ubfx", "sbfx", "rev", "rev16", "revsh", "rbit", "nop", "it",
    "movw", "movt", "neg", "vadd", "vsub", "vmul", "vnmul", "vabs", "vneg", "vcmp", "vcmpe", "vcvt",
    "vmov", "vmrs", "vmsr", "vcvtr",
}
_FIXED = {"mla": 2, "mls": 2, "vfma": 3, "vfms": 3, "vfnma": 3, "vfnms": 3, "vmla": 3, "vmls": 3,
          "vnmla": 3, "vnmls": 3, "vdiv": 14, "vsqrt": 14, "vldr": 2, "vstr": 2}
_SINGLE_LOADS = {"ldr", "ldrb", "ldrh", "ldrsb", "ldrsh"}
_SINGLE_STORES = {"str", "strb", "strh"}
_MULTIPLE = {"ldm", "ldmia", "ldmdb", "ldmfd", "stm", "stmia", "stmdb", "stmea", "push", "pop", "vldm", "vldmia",
             "vldmdb", "vstm", "vstmia", "vstmdb", "vpush", "vpop"}
_BRANCHES = {"b", "bl", "bx", "blx", "cbz", "cbnz"}
_KNOWN = _ONE_CYCLE | set(_FIXED) | _SINGLE_LOADS | _SINGLE_STORES | _MULTIPLE | _BRANCHES | {"ldrd", "strd"}
_CONDITIONS = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")


@dataclass(frozen=True)
class Instruction:
    address: int
    size: int        # bytes: 2 or 4
    mnemonic: str    # as objdump writes it (with condition and width suffixes)
    operands: str

    @functools.cached_property
    def base(self) -> str:
        """The mnemonic without width suffix, data type, condition code or S flag: 'ldmia.w' -> 'ldmia'."""
        return _base_mnemonic(self.mnemonic)


@dataclass(frozen=True)
class MemoryModel:
    name: str
    flash_wait_states: int = 0  # added per data beat read below FLASH_END


ZERO_WAIT = MemoryModel("zero wait states (TRM ideal)", 0)
FLASH_168MHZ = MemoryModel(f"weights in flash, {STM32F4_WAIT_STATES} wait states (STM32F4 at 168 MHz)",
                           STM32F4_WAIT_STATES)


@dataclass
class CycleEstimate:
    function: str
    memory: MemoryModel
    instructions: int
    cycles: int
    by_mnemonic: Counter = field(default_factory=Counter)      # cycles per base mnemonic
    count_by_mnemonic: Counter = field(default_factory=Counter)
    flash_beats: int = 0                                        # data words read from flash
    by_address: Counter = field(default_factory=Counter)        # cycles per instruction address

    def top(self, n: int = 10) -> list[tuple[str, int, int]]:
        """(mnemonic, cycles, executions) of the n mnemonics that cost the most."""
        return [(m, c, self.count_by_mnemonic[m]) for m, c in self.by_mnemonic.most_common(n)]

    def by_function(self, spans: list[tuple[int, int, str]]) -> dict[str, int]:
        """Cycles per function, from `m4_trace.function_spans` of the image (inlined code counts for the
        function it was inlined into), most first."""
        out: Counter = Counter()
        starts = [start for start, _, _ in spans]
        for address, cycles in self.by_address.items():
            k = bisect.bisect_right(starts, address) - 1
            inside = k >= 0 and address < spans[k][0] + spans[k][1]
            out[spans[k][2] if inside else f"0x{address:x}"] += cycles
        return dict(out.most_common())

    def to_dict(self) -> dict:
        return {"function": self.function, "memory": self.memory.name,
                "flash_wait_states": self.memory.flash_wait_states, "instructions": self.instructions,
                "cycles": self.cycles, "cycles_per_instruction": round(self.cycles / max(self.instructions, 1), 4),
                "flash_beats": self.flash_beats,
                "top10": [{"mnemonic": m, "cycles": c, "executed": k} for m, c, k in self.top(10)]}


def _base_mnemonic(mnemonic: str) -> str:
    m = mnemonic.split(".")[0]
    if m in _KNOWN:
        return m
    for cond in _CONDITIONS:  # movne, beq, addeq ...
        if m.endswith(cond) and len(m) > len(cond) and m[:-len(cond)] in _KNOWN:
            return m[:-len(cond)]
    if m.endswith("s") and m[:-1] in _ONE_CYCLE:  # adds, movs, lsls ...
        return m[:-1]
    if m.startswith("it"):  # ite, itt, itete ...
        return "it"
    return m


_LINE = re.compile(r"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{4}\s?){1,2})\s+(\S+)\s*(.*)$")


def disassemble(elf: Path) -> dict[int, Instruction]:
    """Every instruction of the image by address (objdump's Thumb-2 disassembly)."""
    objdump = shutil.which("arm-none-eabi-objdump")
    if objdump is None:
        raise ToolchainError("arm-none-eabi-objdump not found (apt-get install binutils-arm-none-eabi)")
    text = subprocess.run([objdump, "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    out: dict[int, Instruction] = {}
    for line in text.splitlines():
        m = _LINE.match(line)
        if m is None or m.group(3).startswith("."):
            continue
        raw = m.group(2).split()
        out[int(m.group(1), 16)] = Instruction(int(m.group(1), 16), 2 * len(raw), m.group(3),
                                               m.group(4).split(";")[0].split("@")[0].strip())
    return out


def _registers_in(text: str) -> list[int]:
    return [_REG[t] for t in re.findall(r"\b(r1[0-5]|r[0-9]|sb|sl|fp|ip|sp|lr|pc)\b", text)]


def _register_list_size(operands: str) -> int:
    """N of a multiple load/store: core registers, or S registers (ranges like s16-s23 or d8-d9)."""
    inside = operands[operands.index("{") + 1:operands.index("}")]
    n = 0
    for item in (i.strip() for i in inside.split(",")):
        span = re.fullmatch(r"([rsd])(\d+)-[rsd](\d+)", item)
        if span:
            count = int(span.group(3)) - int(span.group(2)) + 1
            n += 2 * count if span.group(1) == "d" else count
        else:
            n += 2 if item.startswith("d") else 1
    return n


def _address_register(ins: Instruction) -> int | None:
    """The register whose value says where a load or store goes (the base), None if not a memory access."""
    if "[" in ins.operands:
        regs = _registers_in(ins.operands[ins.operands.index("["):])
        return regs[0] if regs else None
    if ins.base in ("push", "pop", "vpush", "vpop"):
        return 13
    if ins.base in _MULTIPLE:
        regs = _registers_in(ins.operands.split("{")[0])
        return regs[0] if regs else None
    return None


def _destination(ins: Instruction) -> int | None:
    regs = _registers_in(ins.operands.split(",")[0])
    return regs[0] if regs else None


def _refill(target: int, code: Mapping[int, Instruction], unpredictable: bool) -> int:
    """P for a branch to `target` (see the module docstring)."""
    ins = code.get(target)
    p = 2 if ins is not None and ins.size == 4 and target % 4 else 1
    return p + int(unpredictable)


def estimate(trace: CallTrace, code: Mapping[int, Instruction], memory: MemoryModel = ZERO_WAIT) -> CycleEstimate:
    """Cycles of `trace` on a Cortex-M4 under `memory` (the rules in the module docstring)."""
    est = CycleEstimate(trace.function, memory, len(trace), 0)
    prev: Instruction | None = None
    prev_load_dest: int | None = None
    n = len(trace.pcs)
    for i, pc in enumerate(trace.pcs):
        ins = code.get(pc)
        if ins is None:
            raise ToolchainError(f"{trace.function}: no instruction at 0x{pc:x} in the disassembly")
        regs = trace.regs[i]
        nxt = trace.pcs[i + 1] if i + 1 < n else trace.return_to
        base = ins.base
        beats = 0
        writes_pc = "pc" in ins.operands.split(",")[0] or (base in ("pop", "ldm", "ldmia") and "pc" in ins.operands)
        if base in _SINGLE_LOADS or base in _SINGLE_STORES:
            pipelined = prev is not None and (prev.base in _SINGLE_LOADS or prev.base in _SINGLE_STORES)
            addr_reg = _address_register(ins)
            if pipelined and prev_load_dest is not None and addr_reg == prev_load_dest:
                pipelined = False
            if base in _SINGLE_STORES and len(_registers_in(ins.operands.split("[", 1)[1].split("]")[0])) == 1:
                cycles = 1  # a store with an immediate (or no) offset
            else:
                cycles = 1 if pipelined else 2
            beats = 1 if base in _SINGLE_LOADS else 0
            if base == "ldr" and writes_pc:
                cycles += _refill(nxt, code, unpredictable=True)
        elif base in ("ldrd", "strd"):
            cycles, beats = 3, (2 if base == "ldrd" else 0)
        elif base in _MULTIPLE:
            count = _register_list_size(ins.operands)
            cycles = 1 + count
            if base in ("ldm", "ldmia", "ldmdb", "ldmfd", "pop", "vldm", "vldmia", "vldmdb", "vpop"):
                beats = count
            if writes_pc:
                cycles += _refill(nxt, code, unpredictable=True)
        elif base in _BRANCHES:
            taken = nxt != pc + ins.size
            from_register = base in ("bx", "blx") and ins.operands.strip() in _REG
            cycles = 1 + (_refill(nxt, code, unpredictable=from_register) if taken else 0)
        elif base in _FIXED:
            cycles = _FIXED[base]
            beats = 1 if base == "vldr" else 0
        elif base in _ONE_CYCLE:
            cycles = 1
            if base in ("mov", "add") and writes_pc:
                cycles += _refill(nxt, code, unpredictable=True)
        else:
            raise ToolchainError(f"{trace.function}: no Cortex-M4 timing for '{ins.mnemonic} {ins.operands}' at "
                                 f"0x{pc:x}; add it to toolchain/deploy/m4_timing.py from the TRM's tables")
        if beats:
            base_reg = _address_register(ins)
            if base_reg is not None and (base_reg == 15 or regs[base_reg] < FLASH_END):
                cycles += beats * memory.flash_wait_states
                est.flash_beats += beats
        est.cycles += cycles
        est.by_mnemonic[base] += cycles
        est.by_address[pc] += cycles
        est.count_by_mnemonic[base] += 1
        prev = ins
        prev_load_dest = _destination(ins) if base in _SINGLE_LOADS else None
    return est
