"""The bundle's C on the rig's microcontroller: a Cortex-M4F build and the memory it takes.

Contract: :func:`memory` cross-compiles every ``*.c`` of a bundle's ``c/`` folder for the STM32's core
(``arm-none-eabi-gcc -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -mthumb -std=c99 -O2
-DRT_FLOAT -Wall -Wextra -Werror``, one object per file in a temporary folder) and sums
``arm-none-eabi-size``'s columns: ``flash_bytes`` = text + data (code, constant tables, initialised
data), ``ram_bytes`` = data + bss (the loops' state and the workspace; no heap, and the stack is not
counted), and ``image_slots_ram_bytes``: the two ``rt_image`` objects (``c/rt_image.h``) a firmware that
accepts uploaded controller images keeps (the active one and the one an upload loads into). Where the cross-compiler is not installed (Debian: ``gcc-arm-none-eabi``,
``libnewlib-arm-none-eabi``) the figures are None and ``reason`` says so; a compiler that fails is a
:class:`~pipeline.deploy.bundle.BundleError` with its first message. The objects are not linked: the
figures are the bundle's own, the firmware's start-up code and newlib's libm are not in them.

:func:`qemu_run` links the same objects with a start-up file, a linker script and a harness holding
the test vectors for QEMU's ``mps2-an386`` board (a Cortex-M4 with its FPU, semihosting I/O), runs
every shipped controller over its vectors there and returns the error against Python and the
instructions per step (``-icount shift=0``: one instruction per virtual nanosecond, counted by
SysTick around each step; the estimate for the rig's 168 MHz STM32 at one instruction per cycle).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["memory", "qemu_run", "ARM_FLAGS", "ARM_CC", "ARM_SIZE", "QEMU"]

ARM_CC, ARM_SIZE = "arm-none-eabi-gcc", "arm-none-eabi-size"
ARM_FLAGS = ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb", "-std=c99", "-O2", "-DRT_FLOAT",
             "-Wall", "-Wextra", "-Werror", "-ffunction-sections", "-fdata-sections")


def memory(c_dir: Path) -> dict[str, Any]:
    """``{"flash_bytes", "ram_bytes", "text", "data", "bss", "compiler", "flags", "reason"}`` (module docstring)."""
    from pipeline.deploy.bundle import BundleError

    cc, size = shutil.which(ARM_CC), shutil.which(ARM_SIZE)
    out: dict[str, Any] = {"flash_bytes": None, "ram_bytes": None, "compiler": None, "flags": list(ARM_FLAGS),
                           "reason": None}
    if cc is None or size is None:
        out["reason"] = f"{ARM_CC} / {ARM_SIZE} not installed (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi)"
        return out
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout.splitlines()
    out["compiler"] = version[0] if version else cc
    sources = sorted(Path(c_dir).glob("*.c"))
    with tempfile.TemporaryDirectory(prefix="rigtwin-arm-") as tmp:
        objs = []
        for src in sources:
            obj = Path(tmp) / (src.stem + ".o")
            r = subprocess.run([cc, *ARM_FLAGS, "-c", str(src), "-o", str(obj)], capture_output=True, text=True,
                               timeout=600)
            if r.returncode != 0:
                msg = (r.stderr.strip().splitlines() or ["(no message)"])[0]
                raise BundleError(f"{src}: {ARM_CC} failed (exit {r.returncode}): {msg}")
            objs.append(str(obj))
        r = subprocess.run([size, "-t", *objs], capture_output=True, text=True, timeout=60)
        if r.returncode != 0:
            raise BundleError(f"{c_dir}: {ARM_SIZE} failed (exit {r.returncode}): {r.stderr.strip()[:200]}")
        slots = None
        if (Path(c_dir) / "rt_image.h").is_file():
            src = Path(tmp) / "slots.c"
            src.write_text('#include "rt_image.h"\nrt_image rt_image_slots[2];\n', encoding="utf-8")
            rs = subprocess.run([cc, *ARM_FLAGS, "-I", str(c_dir), "-c", str(src), "-o", str(src.with_suffix(".o"))],
                                capture_output=True, text=True, timeout=600)
            rz = subprocess.run([size, str(src.with_suffix(".o"))], capture_output=True, text=True, timeout=60)
            if rs.returncode != 0 or rz.returncode != 0:
                raise BundleError(f"{src}: {ARM_CC} failed: {(rs.stderr or rz.stderr).strip()[:200]}")
            slots = int(rz.stdout.strip().splitlines()[-1].split()[2])
    total = r.stdout.strip().splitlines()[-1].split()  # text data bss dec hex (TOTALS)
    text, data, bss = (int(v) for v in total[:3])
    out.update(text=text, data=data, bss=bss, flash_bytes=text + data, ram_bytes=data + bss,
               image_slots_ram_bytes=slots)
    return out


# ---------------------------------------------------------------------------------------------------
# The test vectors on an emulated Cortex-M4F: QEMU's mps2-an386 board, semihosting

QEMU = "qemu-system-arm"
#: the AN386's SysTick runs at 25 MHz; with ``-icount shift=0`` QEMU retires one instruction per virtual ns
TICK_INSTRUCTIONS = 40

_STARTUP = r"""/* Cortex-M4F start-up for QEMU's mps2-an386 (semihosting: newlib rdimon's _start runs main, then exit). */
#include <stdint.h>
extern void _start(void);
extern uint32_t __stack_top;
void Reset_Handler(void) {
    *(volatile uint32_t *)0xE000ED88 |= (0xFu << 20); /* CPACR: the FPU (CP10, CP11) */
    __asm volatile("dsb\n isb");
    _start();
    for (;;) {}
}
void Default_Handler(void) { for (;;) {} }
__attribute__((section(".isr_vector"), used)) const void *const rt_vectors[16] = {
    &__stack_top, (const void *)Reset_Handler, (const void *)Default_Handler, (const void *)Default_Handler,
    (const void *)Default_Handler, (const void *)Default_Handler, (const void *)Default_Handler, 0, 0, 0, 0,
    (const void *)Default_Handler, (const void *)Default_Handler, 0, (const void *)Default_Handler,
    (const void *)Default_Handler};
"""

_LINKER = """MEMORY { CODE (rwx) : ORIGIN = 0x00000000, LENGTH = 4M  RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M }
__stack_top = ORIGIN(RAM) + LENGTH(RAM);
SECTIONS { .isr_vector 0x0 : { KEEP(*(.isr_vector)) } > CODE }
INSERT BEFORE .init;
"""


def _harness(vectors: dict[str, dict[str, Any]], steps: int) -> str:
    """main(): per controller, ``steps`` samples of its vectors' closed loop (the bundle's model step as the
    plant, the recorded measurement noise, the loop's delay and input bounds:
    :func:`pipeline.deploy.bundle.closed_loop_replay` in C), the controller's step timed by SysTick
    (reloaded between samples, so it never wraps), each input printed; one line per controller."""
    import numpy as np

    lines = ['#include <stdio.h>', '#include <stdint.h>', '#include <string.h>', '#include "rt_bundle.h"',
             "static volatile uint32_t *const SYST = (volatile uint32_t *)0xE000E010; /* CSR, RVR, CVR */"]
    body = []

    def table(name: str, key: str, values: Any) -> None:
        flat = ", ".join(repr(float(x)) for x in np.asarray(values, float).ravel())
        lines.append(f"static const rt_real {name.upper()}_{key.upper()}[] = {{{flat}}};")

    for name, v in vectors.items():
        table(name, "ref", v["ref"][:steps])
        table(name, "noise", v["noise"][:steps])
        table(name, "x0", v["x0"])
        table(name, "bounds", v["bounds"])
        delay, i0, i1 = (int(x) for x in v["loop"])
        body.append(f"""    {{
        uint64_t ticks = 0;
        rt_real x[RT_BUNDLE_NX], xn[RT_BUNDLE_NX], y[RT_BUNDLE_NY], u[RT_BUNDLE_NU];
        rt_real line[{delay} + 1][RT_BUNDLE_NU];
        memcpy(x, {name.upper()}_X0, sizeof x);
        memset(line, 0, sizeof line);
        rt_bundle_{name}_reset();
        for (int k = 0; k < {steps}; k++) {{
            y[0] = x[{i0}] + {name.upper()}_NOISE[2 * k];
            y[1] = x[{i1}] + {name.upper()}_NOISE[2 * k + 1];
            SYST[2] = 0;
            const uint32_t t0 = SYST[2] ? SYST[2] : 0xFFFFFFu;
            const int st = rt_bundle_{name}_step(y, {name.upper()}_REF + k * RT_BUNDLE_NY, u);
            ticks += t0 - SYST[2];
            if (st != 0) {{ printf("FAIL {name} %d %d\\n", k, st); return 2; }}
            printf("U {name} %d", k);
            for (int j = 0; j < RT_BUNDLE_NU; j++) {{
                const rt_real lo = {name.upper()}_BOUNDS[j], hi = {name.upper()}_BOUNDS[RT_BUNDLE_NU + j];
                u[j] = u[j] < lo ? lo : u[j] > hi ? hi : u[j];
                printf(" %.9g", (double)u[j]);
                line[{delay}][j] = u[j];
            }}
            printf("\\n");
            rt_bundle_model_step(x, line[0], xn);  /* the oldest input in flight acts */
            memmove(line[0], line[1], sizeof line[0] * {delay});
            memcpy(x, xn, sizeof x);
        }}
        printf("TICKS {name} %llu\\n", (unsigned long long)ticks);
    }}""")
    lines.append("int main(void) {\n    SYST[1] = 0xFFFFFFu;\n    SYST[2] = 0;\n    SYST[0] = 5; /* the processor clock, no interrupt */\n"
                 + "\n".join(body) + "\n    return 0;\n}\n")
    return "\n".join(lines)


def qemu_run(bundle: Path, steps: int | None = None, timeout_s: float = 600.0) -> dict[str, Any]:
    """The bundle's test vectors on QEMU's mps2-an386 (a Cortex-M4 with FPU, float32 build, semihosting):
    per shipped controller ``{"max_rel_error", "instructions_per_step", "ms_at_168mhz", "steps"}`` (error as
    :func:`pipeline.deploy.bundle.c_error`'s; instructions from QEMU's ``-icount shift=0``, one per virtual
    ns, counted by SysTick around each step). ``{"reason": ...}`` where the cross-compiler or QEMU is missing."""
    import numpy as np

    from pipeline.deploy.bundle import BundleError, rel_error, verify_bundle

    cc, qemu = shutil.which(ARM_CC), shutil.which(QEMU)
    if cc is None or qemu is None:
        return {"reason": f"{ARM_CC} / {QEMU} not installed (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi "
                          "qemu-system-arm)"}
    bundle = Path(bundle)
    manifest = verify_bundle(bundle)
    v = np.load(bundle / "test_vectors.npz", allow_pickle=False)
    vec = {name: {k: v[f"{name}_{k}"] for k in ("y", "ref", "u", "x0", "noise", "loop", "bounds")}
           for name in manifest["controllers"]}
    n = min(len(x["y"]) for x in vec.values()) if steps is None else int(steps)
    with tempfile.TemporaryDirectory(prefix="rigtwin-qemu-") as tmp:
        t = Path(tmp)
        (t / "startup.c").write_text(_STARTUP)
        (t / "harness.c").write_text(_harness(vec, n))
        (t / "mps2.ld").write_text(_LINKER)
        elf = t / "vectors.elf"
        flags = [f for f in ARM_FLAGS if f not in ("-Werror",)]
        cmd = [cc, *flags, "--specs=rdimon.specs", f"-I{bundle / 'c'}", "-Wl,-T," + str(t / "mps2.ld"),
               "-Wl,-Ttext-segment=0x0", str(t / "startup.c"), str(t / "harness.c"),
               *map(str, sorted((bundle / "c").glob("*.c"))), "-lm", "-o", str(elf)]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            raise BundleError(f"{bundle / 'c'}: the Cortex-M4F vector build failed: "
                              f"{(r.stderr.strip().splitlines() or ['?'])[0]}")
        r = subprocess.run([qemu, "-M", "mps2-an386", "-nographic", "-semihosting-config", "enable=on,target=native",
                            "-icount", "shift=0", "-kernel", str(elf)], capture_output=True, text=True,
                           timeout=timeout_s)
    if r.returncode != 0:
        raise BundleError(f"{bundle}: the test vectors on QEMU mps2-an386 exited {r.returncode}: "
                          f"{(r.stdout.strip().splitlines() or [r.stderr.strip()])[-1][:200]}")
    got: dict[str, list[list[float]]] = {name: [] for name in vec}
    ticks: dict[str, int] = {}
    for line in r.stdout.splitlines():
        parts = line.split()
        if parts[:1] == ["U"]:
            got[parts[1]].append([float(x) for x in parts[3:]])
        elif parts[:1] == ["TICKS"]:
            ticks[parts[1]] = int(parts[2])
    out: dict[str, Any] = {}
    for name, x in vec.items():
        if len(got[name]) != n or name not in ticks:
            raise BundleError(f"{bundle}: QEMU returned {len(got[name])} of {n} samples of {name}")
        instr = ticks[name] * TICK_INSTRUCTIONS / n
        out[name] = {"max_rel_error": rel_error(np.array(got[name]), x["u"][:n]), "instructions_per_step": instr,
                     "ms_at_168mhz": instr / 168e6 * 1e3, "steps": n}
    return out
