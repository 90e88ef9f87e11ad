"""Run the test sweeps on forced CPU devices, optionally as one of several jax.distributed processes.

Usage: ``python sweep_worker.py OUT_DIR DEVICES WHAT [PROCESS_ID NUM_PROCESSES PORT]``, WHAT a
comma-separated subset of equilibrium,modal,climb. Every process computes those sweeps of
``tests/sweep_setup.py``'s cases with the batch sharded over all devices of all processes;
process 0 writes them to OUT_DIR as NetCDF (the parent test compares them with the
single-device results case by case). Not collected by pytest (no ``test_`` prefix).
"""

from __future__ import annotations

import os
import sys


def main(argv):
    out, devices, what = argv[0], int(argv[1]), argv[2].split(",")
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    import jax

    if len(argv) > 3:
        process_id, num_processes, port = int(argv[3]), int(argv[4]), int(argv[5])
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(
            coordinator_address=f"127.0.0.1:{port}", num_processes=num_processes, process_id=process_id
        )
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import sweep_setup as cases  # the test's cases, shared with tests/test_sweep.py

    from tether_jax.sweeps import save_sweep

    assert len(jax.local_devices()) == devices, jax.local_devices()
    sweeps = {"equilibrium": cases.equilibrium_sweep, "modal": cases.modal_sweep, "climb": cases.climb_sweep}
    if jax.process_count() > 1:  # the climbs also check their checkpoint folder across the processes
        sweeps["climb"] = lambda: cases.climb_sweep(checkpoint_dir=os.path.join(out, "climb.ckpt"))
    results = {name: sweeps[name]() for name in what}
    if jax.process_index() == 0:
        for name, ds in results.items():
            ds.attrs["devices"] = jax.device_count()
            ds.attrs["processes"] = jax.process_count()
            save_sweep(ds, os.path.join(out, f"{name}.nc"))
    print(
        f"process {jax.process_index()} of {jax.process_count()}: {jax.device_count()} devices, done",
        flush=True,
    )


if __name__ == "__main__":
    main(sys.argv[1:])
