"""What every benchmark JSON records about the machine (``aniso_rl.machine``), and its one-line summary."""

from __future__ import annotations

from aniso_rl.machine import (  # noqa: F401  (the benchmarks import these from here)
    FLAGS_OF_INTEREST,
    bf16_skip_reason,
    count_flops,
    cpu_description,
    machine_record,
    matmul_peak_gflops,
)


def print_machine(record: dict) -> None:
    cpu = record["cpu"]
    peaks = record["matmul_peak_gflops"]
    print(f"CPU: {cpu['model']} ({cpu['cpus']} cpus; flags: {' '.join(cpu['flags']) or 'none of interest'}), "
          f"{record['threads']} threads, load {record['load_average'][0]:.2f}; matmul 2048^3: "
          f"{peaks['fp32']:.0f} GFLOP/s fp32, {peaks['bf16']:.0f} GFLOP/s bf16"
          + ("" if record.get("bf16_matmul_hardware", True) else f" (no bf16 hardware: {record['bf16_peak_size']}^3)"))
