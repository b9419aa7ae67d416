"""Ctrl-C interrupts a running forward: SIGINT during a long `register` raises
KeyboardInterrupt from inside the call (the wait polls Python's signal handlers while the
forward runs without the GIL), not after it returns."""

import subprocess
import sys

SCRIPT = r"""
import os, signal, sys, threading
import numpy as np
import unicorrn

model = unicorrn.Model.load(weights=sys.argv[1], preset="tiny", threads=1)
rng = np.random.default_rng(0)
src = rng.normal(size=(20000, 3)).astype(np.float32)
# A helper thread sends SIGINT once the main thread is inside the call (the call releases
# the GIL, so the helper runs; the forward takes about 7 s here, far longer than the 0.3 s wait).
threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
try:
    model.register(src, src, cycle=False)
except KeyboardInterrupt:
    print("interrupted inside the call", flush=True)
    os._exit(0)
print("the call returned before the interrupt", flush=True)
"""


def test_ctrl_c_interrupts_a_forward(weights):
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(weights)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "interrupted inside the call" in done.stdout, done.stdout + done.stderr
