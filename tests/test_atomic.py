"""catalog.atomic: products get the user's umask, and writing one never changes the process umask
(it used to be set and restored on every call, which raced with other threads' file creation)."""

from __future__ import annotations

import os
import stat
import threading

from catalog.atomic import atomic_output, current_umask


def _umask_now() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1], 8) for line in f if line.startswith("Umask:"))


def test_atomic_writes_under_threads_never_touch_the_umask(tmp_path):
    before = os.umask(0o027)
    try:
        assert current_umask() in (0o027, before)  # read once: whichever was in force first
        mask = current_umask()
        stop = threading.Event()
        errors = []

        def writer(k):
            i = 0
            while not stop.is_set():
                out = tmp_path / f"w{k}-{i % 5}.txt"
                with atomic_output(out) as tmp:
                    with open(tmp, "w") as f:
                        f.write("x")
                if stat.S_IMODE(out.stat().st_mode) != 0o666 & ~mask:
                    errors.append(oct(out.stat().st_mode))
                i += 1

        threads = [threading.Thread(target=writer, args=(k,)) for k in range(2)]
        for t in threads:
            t.start()
        seen = {_umask_now() for _ in range(3000)}
        stop.set()
        for t in threads:
            t.join()
        assert seen == {0o027}
        assert not errors
    finally:
        os.umask(before)
