# FTCS with obstacles (zero flux through faces to occupied cells), the loop
# a numba user would write; single-threaded. Measures cell updates/s.
import time, numpy as np, numba

@numba.njit(cache=False, fastmath=False)
def step(u, m, out, ax, ay):
    h, w = u.shape
    for r in range(h):
        for c in range(w):
            x = u[r, c]
            acc = 0.0
            if c > 0: acc += ax * m[r, c-1] * (u[r, c-1] - x)
            if c < w-1: acc += ax * m[r, c+1] * (u[r, c+1] - x)
            if r > 0: acc += ay * m[r-1, c] * (u[r-1, c] - x)
            if r < h-1: acc += ay * m[r+1, c] * (u[r+1, c] - x)
            out[r, c] = m[r, c] * (x + acc)

@numba.njit(cache=False)
def step_inner(u, m, out, ax, ay):
    # Interior only, no branches: the fastest plain numba loop.
    h, w = u.shape
    for r in range(1, h-1):
        for c in range(1, w-1):
            x = u[r, c]
            out[r, c] = m[r, c] * (x + ax * (m[r, c-1] * (u[r, c-1] - x) + m[r, c+1] * (u[r, c+1] - x))
                                   + ay * (m[r-1, c] * (u[r-1, c] - x) + m[r+1, c] * (u[r+1, c] - x)))

def numpy_step(u, m, out, ax, ay):
    x = u[1:-1, 1:-1]
    out[1:-1, 1:-1] = m[1:-1, 1:-1] * (x + ax * (m[1:-1, :-2] * (u[1:-1, :-2] - x) + m[1:-1, 2:] * (u[1:-1, 2:] - x))
                                       + ay * (m[:-2, 1:-1] * (u[:-2, 1:-1] - x) + m[2:, 1:-1] * (u[2:, 1:-1] - x)))

for n in (256, 1024, 4096):
    r, c = np.mgrid[0:n, 0:n]
    wall = ((r % 40 == 0) & ((c % 40) // 4 != 5)) | ((c % 40 == 0) & ((r % 40) // 4 != 5))
    m = (~wall).astype(np.float32)
    u = (20 + (np.arange(n*n) * 2654435761 % 1000) * 0.3).astype(np.float32).reshape(n, n)
    out = np.empty_like(u)
    ax = ay = np.float32(0.25)
    for name, f in (("numba", step), ("numba_inner", step_inner), ("numpy", numpy_step)):
        f(u, m, out, ax, ay)
        reps = max(3, int(2e8 // (n*n)))
        t = time.perf_counter()
        for _ in range(reps):
            f(u, m, out, ax, ay)
        dt = time.perf_counter() - t
        print(f"{name} {n}: {n*n*reps/dt/1e9:.3f} G cell updates/s")
