"""Multi-host feeding: two processes (jax.distributed over gloo on the CPU), two devices each, run one
batch program through `rollout.batch_program`; each feeds only its own devices, and both get back the
whole batch, equal to the one-process result. The program closes over a replicated constant, as the
rollout does with its house bank. The package is imported before jax.distributed.initialize, as the
CLI's --distributed does: importing it must not start a JAX backend."""
import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec
    from omninav_jax.eval import run                       # importing the package starts no backend,
    from omninav_jax.eval.rollout import batch_program, _replicate      # so `omninav run --distributed` can
    pid, n, port = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    if n > 1:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=n, process_id=pid)  # here
    mesh = Mesh(np.array(jax.devices()), ("batch",))
    sh = NamedSharding(mesh, PartitionSpec("batch"))
    table = _replicate(jnp.linspace(0.0, 1.0, 16), NamedSharding(mesh, PartitionSpec()))
    def episode(x, k):
        return {"y": jnp.sin(x) * table[k % 16], "k": k * 3}
    fn = batch_program(jax.jit(jax.vmap(episode), in_shardings=(sh, sh), out_shardings=sh), sh)
    x = np.linspace(-2.0, 2.0, 8, dtype=np.float32)
    out = fn(x, np.arange(8, dtype=np.int32))
    print(json.dumps({"devices": len(jax.devices()), "local": jax.local_device_count(),
                      "y": np.asarray(out["y"]).tolist(), "k": np.asarray(out["k"]).tolist()}))
""")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(pid, n, port):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    return subprocess.Popen([sys.executable, "-c", SCRIPT, str(pid), str(n), str(port)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _result(p):
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def test_two_processes_feed_their_devices_and_gather_the_batch():
    port = _free_port()
    procs = [_start(i, 2, port) for i in range(2)]
    two = [_result(p) for p in procs]
    one = _result(_start(0, 1, 0))
    assert one["devices"] == 2 and all(r["devices"] == 4 and r["local"] == 2 for r in two)
    for r in two:
        np.testing.assert_allclose(r["y"], one["y"], rtol=1e-6)
        assert r["k"] == one["k"] == [3 * i for i in range(8)]
