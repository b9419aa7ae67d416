"""The GIL is released during a forward: two Python threads run two forwards at once.

Each result says when its forward ran (`started_at`, `seconds`, measured inside the call on
the worker thread); with the GIL held for a whole call, two calls could only run one after
the other and their intervals could not overlap."""

import threading

import numpy as np


def test_two_threads_run_two_forwards_concurrently(model):
    rng = np.random.default_rng(0)
    src = rng.normal(size=(3000, 3)).astype(np.float32)
    tgt = rng.normal(size=(3000, 3)).astype(np.float32)
    start = threading.Barrier(2)
    results = [None, None]

    def work(i):
        start.wait()
        results[i] = model.register(src, tgt, cycle=False, seed=i)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    (a, b) = sorted(results, key=lambda r: r.started_at)
    assert a.seconds > 0 and b.seconds > 0
    assert b.started_at < a.started_at + a.seconds, (
        f"the second forward started {b.started_at - a.started_at:.3f} s after the first, "
        f"which ran {a.seconds:.3f} s: they did not overlap"
    )

