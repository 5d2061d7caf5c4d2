# Reference for tests/filterpy_reference.rs: a filterpy UKF of the same model (SPEC §2–§4, dipole L = 1)
# on fixtures/reference/filterpy-sphere-input.csv (the sphere fixture before ChaCha20 noise) with alpha = 1e-3, sigma points redrawn before each update as SPEC §4 says.
# Usage: python3 tools/filterpy_reference.py fixtures/reference/filterpy-sphere-input.csv 1 1e-3 fixtures/reference/filterpy-sphere-alpha1e-3.csv 0.146,0.494,0.0105 0.1,0.3,0.02
# Columns of the output: t, d, theta, a, sd_d, sd_theta, sd_a (the posterior after each row's update).
import sys, numpy as np
from filterpy.kalman import UnscentedKalmanFilter, MerweScaledSigmaPoints
path, L, alpha, out, x0, sd0 = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4], [float(v) for v in sys.argv[5].split(',')], [float(v) for v in sys.argv[6].split(',')]
data = np.genfromtxt(path, delimiter=",", names=True)
E = np.array([[-0.1,0],[-0.03,0],[0.04,0],[0.1,0]]); R = np.array([0.01,0.0084,0.0091,0.0089]); g=0.04; U=5.0
kap = np.array([l/(l+1.0) for l in range(1,L+1)])
def reduce(K): return K[0,0]-K[1:,0][:,None]-K[0,1:][None,:]+K[1:,1:]
D = np.linalg.norm(E[:,None,:]-E[None,:,:],axis=2); np.fill_diagonal(D,1); A = 1/D; np.fill_diagonal(A,1/R); RA = reduce(A)/(4*np.pi*g)
def hx(x):
    d,th,a = x
    c = np.array([d*np.cos(th), d*np.sin(th)]); u = E-c; n = np.linalg.norm(u,axis=1); uh = u/n[:,None]
    X = uh@uh.T; rr = np.outer(n,n); s = a*a/rr
    Pm, P = np.ones_like(X), X; S = kap[0]*s*X; sl = s
    for l in range(1,L):
        Pn = ((2*l+1)*X*P - l*Pm)/(l+1); sl = sl*s; S += kap[l]*sl*Pn; Pm, P = P, Pn
    return np.linalg.solve(RA + reduce(a/rr*S)/(4*np.pi*g), U*np.ones(3))
ctrl = [0,0]
def fx(x, dt):
    v,w = ctrl; d,th,a = x
    return np.array([d-v*np.cos(th)*dt, th+(v*np.sin(th)/d-w)*dt, a])
pts = MerweScaledSigmaPoints(3, alpha=alpha, beta=2.0, kappa=0.0)
ukf = UnscentedKalmanFilter(dim_x=3, dim_z=3, dt=0.01, hx=hx, fx=fx, points=pts)
ukf.x = np.array(x0); ukf.P = np.diag(np.array(sd0)**2); ukf.R = np.eye(3)*(2e-7)**2; q = np.array([1e-3,3.2e-3,3.2e-4])**2
t = data["t"]; z = np.stack([data["i1"],data["i2"],data["i3"]],axis=1); rows=[]
for k in range(len(t)):
    ukf.sigmas_f = pts.sigma_points(ukf.x, ukf.P); ukf.update(z[k])
    rows.append(np.concatenate([[t[k]], ukf.x, np.sqrt(np.diag(ukf.P))]))
    if k+1 < len(t):
        ctrl[0], ctrl[1] = data["v"][k], data["omega"][k]; dt = t[k+1]-t[k]; ukf.Q = np.diag(q*dt); ukf.predict(dt=dt)
np.savetxt(out, np.array(rows), delimiter=",")
