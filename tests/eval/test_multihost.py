"""Multi-host: two processes (jax.distributed over gloo on the CPU), two devices each.

- Feeding: one batch program through `rollout.batch_program`; each process feeds only its own devices, and
  both get back the whole batch, equal to the one-process result. The program closes over a replicated
  constant, as the rollout does with its house bank. The package is imported before
  jax.distributed.initialize, as the CLI's --distributed does: importing it must not start a JAX backend.
- The episode pool: `rollout.Pool` (slots sharded over all four devices, kept on them between calls) and
  `run._run_pool`'s host loop in both processes, with a toy rollout whose episodes have known, unequal
  lengths: both processes write the same rows with the same records, equal to the one-process run."""
import json
import socket
import subprocess
import sys
import textwrap

import numpy as np

from stand_ins import cpu_devices_env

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


def _start(pid, n, port, script=SCRIPT):
    env = cpu_devices_env(2)
    return subprocess.Popen([sys.executable, "-c", script, str(pid), str(n), str(port)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _result(p):
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


POOL = textwrap.dedent("""
    import functools, json, sys
    import jax, jax.numpy as jnp, numpy as np
    from flax import struct
    from jax.sharding import Mesh, NamedSharding, PartitionSpec
    from omninav_jax.eval import run
    from omninav_jax.eval.rollout import Pool
    pid, n, port = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    if n > 1:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=n, process_id=pid)
    sh = NamedSharding(Mesh(np.array(jax.devices()), ("batch",)), PartitionSpec("batch"))

    @struct.dataclass
    class Slot:
        row: jax.Array
        t: jax.Array
        draw: jax.Array
        done: jax.Array

    class Toy:          # row r's episode lasts `ep` steps; its record is (row, steps, a draw of its key)
        def start(self, ep, params, key):
            return Slot(row=params, t=jnp.int32(0), draw=jax.random.uniform(key), done=ep <= 0)

        def advance(self, slot, ep, params, key, fresh, steps):
            slot = jax.tree.map(lambda a, b: jnp.where(fresh, a, b), self.start(ep, params, key), slot)
            for _ in range(steps):
                t = jnp.where(slot.done, slot.t, slot.t + 1)
                slot = slot.replace(t=t, done=t >= ep)
            return slot, {"row": slot.row, "steps": slot.t, "draw": slot.draw}

    class Rows:
        length = np.array([5, 1, 9, 2, 2, 7, 3, 12, 1, 4], np.int32)
        def rows(self, idx):
            keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(0), i))(jnp.asarray(idx))
            return self.length[idx], np.asarray(idx, np.int32), keys, idx, idx

    toy = Toy()
    fn = jax.jit(jax.vmap(functools.partial(toy.advance, steps=3)), in_shardings=(sh,) * 5, out_shardings=sh,
                 donate_argnums=0)
    pool = Pool(toy, fn, sh, 4, 3)
    out = []
    run._run_pool(Rows(), pool, np.arange(10), lambda rec, rows: out.append(
        {"rows": rows.tolist(), **{k: np.asarray(v).tolist() for k, v in rec.items()}}), 3, None, False)
    print(json.dumps({"devices": len(pool.slots.done.sharding.device_set), "chunks": out}))
""")


def test_two_processes_step_one_pool_and_write_the_same_rows():
    port = _free_port()
    procs = [_start(i, 2, port, POOL) for i in range(2)]
    two = [_result(p) for p in procs]
    one = _result(_start(0, 1, 0, POOL))
    assert one["devices"] == 2 and all(r["devices"] == 4 for r in two)        # the slots span every device
    assert two[0]["chunks"] == two[1]["chunks"] == one["chunks"]
    rows = [r for c in one["chunks"] for r in c["rows"]]
    assert sorted(rows) == list(range(10)) and all(len(c["rows"]) <= 3 for c in one["chunks"])
    length = [5, 1, 9, 2, 2, 7, 3, 12, 1, 4]
    for c in one["chunks"]:
        assert c["row"] == c["rows"] and c["steps"] == [length[r] for r in c["rows"]]


def test_two_processes_feed_their_devices_and_gather_the_batch():
    port = _free_port()
    procs = [_start(i, 2, port) for i in range(2)]
    two = [_result(p) for p in procs]
    one = _result(_start(0, 1, 0))
    assert one["devices"] == 2 and all(r["devices"] == 4 and r["local"] == 2 for r in two)
    for r in two:
        np.testing.assert_allclose(r["y"], one["y"], rtol=1e-6)
        assert r["k"] == one["k"] == [3 * i for i in range(8)]
