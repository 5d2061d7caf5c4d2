# A filterpy UKF of the walled-corner model (SPEC §2–§4: dipole L = 1, insulating sphere and
# walls by images, six states dx, dy, theta_c, d, theta, a), for timing elocate against it side by
# side on the same record. It reads the scenario's record and starts from the scenario's
# `[filter] initial`, so it is the single filter (`filter.search = "off"`), projected for h only.
# Usage: python3 tools/filterpy_corner.py SCENARIO.toml [CSV] [OUT.csv [EVERY]]
# (CSV "" for the scenario's own data.) OUT.csv gets t, the six states and their standard
# deviations after each row's update, every EVERY-th row (1: all). Needs numpy and filterpy
# (pip install filterpy). Prints rows and seconds of filtering on stderr.
import sys, time, tomllib, os, numpy as np
from filterpy.kalman import UnscentedKalmanFilter, MerweScaledSigmaPoints

scenario_path = sys.argv[1]
with open(scenario_path, "rb") as f:
    sc = tomllib.load(f)
data_path = sys.argv[2] if len(sys.argv) > 2 and sys.argv[2] else os.path.join(os.path.dirname(scenario_path), sc["data"])
out = sys.argv[3] if len(sys.argv) > 3 else None
every = int(sys.argv[4]) if len(sys.argv) > 4 else 1
assert sc["scene"] == "corner" and sc.get("model", {}).get("multipole_order", 8) == 1
E = np.array([[e["x"], e.get("y", 0.0)] for e in sc["sensor"]["electrodes"]])
Rad = np.array([e["radius"] for e in sc["sensor"]["electrodes"]])
g, U = sc["medium"]["conductivity"], sc["sensor"]["voltage"]
gs = float(sc["object"]["conductivity"])
chi = (gs - g) / (gs + 2 * g) if np.isfinite(gs) else 1.0
m = len(E) - 1
names = ["dx", "dy", "theta_c", "d", "theta", "a"]
fl = sc["filter"]
x0 = np.array([fl["initial"][k] for k in names]); sd0 = np.array([fl["initial_sd"][k] for k in names])
q = np.array([fl["process_sd"][k] for k in names]) ** 2
msd = fl["measurement_sd"]; msd = np.array(msd if isinstance(msd, list) else [msd] * m)
alpha, beta, kappa = fl.get("alpha", 1.0), fl.get("beta", 2.0), fl.get("kappa", 0.0)

def reduce(K): return K[0, 0] - K[1:, 0][:, None] - K[0, 1:][None, :] + K[1:, 1:]
D = np.linalg.norm(E[:, None, :] - E[None, :, :], axis=2); np.fill_diagonal(D, 1); A = 1 / D; np.fill_diagonal(A, 1 / Rad)
reach = np.max(np.linalg.norm(E, axis=1) + Rad) + 1e-3

def project(x):
    dx, dy, tc, d, th, a = x
    a = max(a, 1e-4); d = max(d, 1e-3)
    c, s = np.cos(tc), np.sin(tc); P = E @ np.array([[c, s], [-s, c]])
    dx = max(dx, np.max(P[:, 0] + Rad)); dy = max(dy, np.max(P[:, 1] + Rad))
    if d - a < reach:
        cen = np.array([d * np.cos(th), d * np.sin(th)])
        for _ in range(4):
            moved = False
            for p, r in zip(E, Rad):
                off = cen - p; n = np.linalg.norm(off); need = a + r + 1e-3
                if n < need:
                    cen = p + off / n * need; moved = True
            if not moved: break
        d, th = np.hypot(*cen), np.arctan2(cen[1], cen[0])
    return np.array([dx, dy, tc, d, th, a])

def hx(x):
    dx, dy, tc, d, th, a = project(x)
    cen = np.array([d * np.cos(th), d * np.sin(th)]); u = E - cen; n = np.linalg.norm(u, axis=1)
    K = A - chi * a ** 3 * (u @ u.T) / np.outer(n ** 3, n ** 3)
    c, s = np.cos(tc), np.sin(tc); P = E @ np.array([[c, s], [-s, c]])
    for img in ([2 * dx - P[:, 0], P[:, 1]], [P[:, 0], 2 * dy - P[:, 1]], [2 * dx - P[:, 0], 2 * dy - P[:, 1]]):
        Q = np.stack(img, axis=1); K = K + 1 / np.linalg.norm(P[:, None, :] - Q[None, :, :], axis=2)
    return np.linalg.solve(reduce(K) / (4 * np.pi * g), U * np.ones(m))

ctrl = [0.0, 0.0]
def fx(x, dt):
    v, w = ctrl; dx, dy, tc, d, th, a = x; d = max(d, 1e-3)
    return np.array([dx - v * np.cos(tc) * dt, dy - v * np.sin(tc) * dt, tc + w * dt,
                     d - v * np.cos(th) * dt, th + (v * np.sin(th) / d - w) * dt, a])

data = np.genfromtxt(data_path, delimiter=",", names=True)
t = data["t"]; z = np.stack([data[f"i{k + 1}"] for k in range(m)], axis=1)
pts = MerweScaledSigmaPoints(6, alpha=alpha, beta=beta, kappa=kappa)
ukf = UnscentedKalmanFilter(dim_x=6, dim_z=m, dt=0.01, hx=hx, fx=fx, points=pts)
ukf.x = x0.copy(); ukf.P = np.diag(sd0 ** 2); ukf.R = np.diag(msd ** 2)
rows = []; start = time.perf_counter()
for k in range(len(t)):
    ukf.sigmas_f = pts.sigma_points(ukf.x, ukf.P); ukf.update(z[k]); ukf.x = project(ukf.x)
    rows.append(np.concatenate([[t[k]], ukf.x, np.sqrt(np.diag(ukf.P))]))
    if k + 1 < len(t):
        ctrl[0], ctrl[1] = data["v"][k], data["omega"][k]; dt = t[k + 1] - t[k]
        ukf.Q = np.diag(q * dt); ukf.predict(dt=dt)
print(f"{len(t)} rows, filtering {time.perf_counter() - start:.2f} s", file=sys.stderr)
if out:
    np.savetxt(out, np.array(rows)[::every], delimiter=",", fmt="%.17g", header="t," + ",".join(names + ["sd_" + k for k in names]), comments="")
