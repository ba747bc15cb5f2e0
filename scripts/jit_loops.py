"""The hot loops of llvmpipe's compiled fragment shader: instructions and uniform gathers per iteration.

    python scripts/jit_loops.py [--mode mip] [--size 256] [--brick 254] [--seconds 3] [--out loops.csv]
                                [--scene blobs|sparse-grey-512] [--skipping none]

Renders ``scripts/brick_price.py``'s scene (``--brick 0``: the single
texture) in a child process for ``--seconds`` under ``perf record``, then
disassembles the child's JIT code with ``gdb`` and prints the innermost
loops (backward branches) that call a function (llvmpipe's texture sampler
is one; the march loop is the hottest) with the share of the samples in
the loop's own code, its instructions and its uniform reads:
in a fragment shader Mesa 22.3's llvmpipe reads a uniform by a
bounds-checked per-lane gather (one ``vpcmpltud`` against the buffer's size,
eight scalar loads), and inside a loop around the out-of-line sampler call
LLVM cannot hoist it.  Needs ``perf`` and ``gdb`` (Linux, x86-64, AVX-512
code; ptrace of a child allowed).  Prints a table and writes a CSV.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_ADDRESS = re.compile(r"^\s*(?:=>\s*)?(0x[0-9a-f]+)(?:\s*<[^>]*>)?:\s*(.*)$")
_BRANCH = re.compile(r"\bj[a-z]+\s+(0x[0-9a-f]+)")


def _child(args: argparse.Namespace) -> None:
    import glvol
    from glvol import synthetic
    from glvol.bench.bricks import _scene
    from glvol.volume import Volume

    if args.scene == "sparse-grey-512":  # glvol bench ess's case of the seeded march (issue 15)
        from glvol.bench.ess import GREY_TF, scene_for, sparse_volume

        scene = scene_for(sparse_volume(args.size), GREY_TF, args.mode, 512, 1.0).with_render(skipping=args.skipping)
    else:
        scene = _scene(Volume(synthetic.blobs(args.size), name="blobs"), 256, args.mode).with_render(
            skipping=args.skipping)
    if args.brick:
        scene = scene.with_render(brick_size=args.brick, memory_budget="2GiB")
    with glvol.Renderer() as renderer:
        renderer.render(scene)
        renderer.finish()
        print("compiled", flush=True)
        end = time.perf_counter() + args.seconds
        while time.perf_counter() < end:
            renderer.render(scene)
            renderer.finish()
        print("done", flush=True)
        sys.stdin.read()  # the parent disassembles while this process waits


def _jit_regions(pid: int) -> list[tuple[int, int]]:
    regions = []
    for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
        fields = line.split()
        if len(fields) == 5 and fields[1].startswith("r-x"):  # anonymous executable: JIT code
            lo, hi = (int(x, 16) for x in fields[0].split("-"))
            regions.append((lo, hi))
    return regions


def _disassemble(pid: int, regions: list[tuple[int, int]]) -> list[tuple[int, str]]:
    commands = [f"disassemble {lo:#x},{hi:#x}" for lo, hi in regions]
    out = subprocess.run(["gdb", "-p", str(pid), "-batch", "-nx", *sum((["-ex", c] for c in commands), [])],
                         capture_output=True, text=True, check=False).stdout
    code = []
    for line in out.splitlines():
        m = _ADDRESS.match(line)
        if m:
            code.append((int(m.group(1), 16), m.group(2)))
    return code


def _loops(code: list[tuple[int, str]], samples: dict[int, int], all_loops: bool = False) -> list[dict[str, object]]:
    at = {address: i for i, (address, _) in enumerate(code)}
    total = max(sum(samples.values()), 1)
    rows = []
    for i, (address, text) in enumerate(code):
        m = _BRANCH.search(text)
        if not m or int(m.group(1), 16) not in at or at[int(m.group(1), 16)] > i:
            continue
        body = code[at[int(m.group(1), 16)]:i + 1]
        calls = sum("call" in t for _, t in body)
        if not calls and not all_loops:
            continue
        hits = sum(samples.get(a, 0) for a, _ in body)
        rows.append({"loop": f"{body[0][0]:#x}", "end": f"{address:#x}", "instructions": len(body), "calls": calls,
                     "uniform_gathers": sum("vpcmpltud" in t for _, t in body),
                     "sample_share": round(hits / total, 3)})
    spans = [(int(str(r["loop"]), 16), int(str(r["end"]), 16)) for r in rows]
    innermost = [r for r, (lo, hi) in zip(rows, spans, strict=True)
                 if not any(lo <= a and b <= hi and (a, b) != (lo, hi) for a, b in spans)]
    innermost.sort(key=lambda r: -float(r["sample_share"]))  # type: ignore[arg-type]
    for r in innermost:
        del r["end"]
    return innermost


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="mip")
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--brick", type=int, default=254, help="brick size; 0: the single texture")
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--scene", choices=("blobs", "sparse-grey-512"), default="blobs",
                        help="blobs: brick_price.py's dense scene; sparse-grey-512: bench ess's sparse mip case")
    parser.add_argument("--skipping", default="none")
    parser.add_argument("--all-loops", action="store_true",
                        help="also loops without a call (a brick walk's: imageLoad is inline)")
    parser.add_argument("--top", type=int, default=4)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args)
        return
    command = [sys.executable, __file__, "--child", "--mode", args.mode, "--size", str(args.size),
               "--brick", str(args.brick), "--seconds", str(args.seconds), "--scene", args.scene,
               "--skipping", args.skipping]
    with tempfile.TemporaryDirectory() as tmp, \
            subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) as child:
        assert child.stdout is not None and child.stdin is not None
        if child.stdout.readline().strip() != "compiled":
            raise SystemExit("jit_loops: the render child failed")
        data = f"{tmp}/perf.data"
        subprocess.run(["perf", "record", "-q", "-o", data, "-p", str(child.pid), "--", "sleep",
                        str(max(args.seconds - 0.5, 0.5))], check=True, capture_output=True)
        child.stdout.readline()  # "done": the child waits, its code still mapped
        ips = subprocess.run(["perf", "script", "-i", data, "-F", "ip"], capture_output=True, text=True,
                             check=True).stdout.split()
        samples: dict[int, int] = {}
        for ip in ips:
            samples[int(ip, 16)] = samples.get(int(ip, 16), 0) + 1
        rows = _loops(_disassemble(child.pid, _jit_regions(child.pid)), samples, args.all_loops)[:args.top]
        child.stdin.close()
    label = f"{args.scene} {args.mode} size {args.size} skipping {args.skipping} " + (
        f"brick {args.brick}" if args.brick else "single texture")
    print(f"{label}: loop | instructions | calls | uniform_gathers | sample_share")
    for row in rows:
        print(" | ".join(str(v) for v in row.values()))
    if args.out is not None:
        from glvol.bench.common import write_csv

        write_csv(args.out, [{"case": label, **row} for row in rows])


if __name__ == "__main__":
    main()
