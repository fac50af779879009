#!/usr/bin/env python3
"""Compare UR5 classic standard-DH forward kinematics with the URDF (ur5.urdf).

DH (UR published):  A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
URDF: joint origin = Trans(xyz) * Rz(yaw) Ry(pitch) Rx(roll), then rotation q about axis.

Reports: the constant transform  base_link <- DH base,  which URDF link origin equals
the DH flange point p_6 for all joint angles, the max position/rotation errors over
random configurations, and whether URDF joint zero == DH joint zero.
Usage: python3 ur5_dh_check.py [path/to/ur5.urdf] [n_samples]
"""
import sys, math, xml.etree.ElementTree as ET
import numpy as np

URDF = sys.argv[1] if len(sys.argv) > 1 else __file__.rsplit("/", 1)[0] + "/ur5.urdf"
N = int(sys.argv[2]) if len(sys.argv) > 2 else 500

D = [0.089159, 0, 0, 0.10915, 0.09465, 0.0823]
A = [0, -0.425, -0.39225, 0, 0, 0]
ALPHA = [math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0]

def rx(t):
    c, s = math.cos(t), math.sin(t); return np.array([[1,0,0],[0,c,-s],[0,s,c]])
def ry(t):
    c, s = math.cos(t), math.sin(t); return np.array([[c,0,s],[0,1,0],[-s,0,c]])
def rz(t):
    c, s = math.cos(t), math.sin(t); return np.array([[c,-s,0],[s,c,0],[0,0,1]])
def hom(R=np.eye(3), p=(0,0,0)):
    T = np.eye(4); T[:3,:3] = R; T[:3,3] = p; return T
def axis_angle(axis, q):
    k = np.asarray(axis, float); k = k / np.linalg.norm(k)
    K = np.array([[0,-k[2],k[1]],[k[2],0,-k[0]],[-k[1],k[0],0]])
    return np.eye(3) + math.sin(q) * K + (1 - math.cos(q)) * K @ K

def dh_frames(theta):
    T = np.eye(4); out = [T.copy()]
    for i in range(6):
        T = T @ hom(rz(theta[i])) @ hom(p=(0,0,D[i])) @ hom(p=(A[i],0,0)) @ hom(rx(ALPHA[i]))
        out.append(T.copy())
    return out  # out[0] = DH base frame 0, out[6] = flange frame 6

def load_urdf(path):
    root = ET.parse(path).getroot()
    joints = {}
    for j in root.findall("joint"):          # direct children only (not <transmission><joint>)
        o = j.find("origin")
        xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
        rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
        ax = j.find("axis")
        axis = [float(v) for v in ax.get("xyz").split()] if ax is not None else [1, 0, 0]
        joints[j.find("child").get("link")] = dict(name=j.get("name"), type=j.get("type"),
            parent=j.find("parent").get("link"), xyz=xyz, rpy=rpy, axis=axis)
    return joints

def urdf_fk(joints, q, base="base_link"):
    """Pose of every link relative to `base`; q: dict joint name -> angle."""
    cache = {base: np.eye(4)}
    def pose(link):
        if link in cache: return cache[link]
        j = joints[link]
        r, p, y = j["rpy"]
        T = pose(j["parent"]) @ hom(rz(y) @ ry(p) @ rx(r), j["xyz"])
        if j["type"] in ("revolute", "continuous"):
            T = T @ hom(axis_angle(j["axis"], q.get(j["name"], 0.0)))
        cache[link] = T; return T
    # only links below base
    for l in joints:
        try: pose(l)
        except KeyError: pass
    return cache

ARM = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
       "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
CHAIN_LINKS = ["shoulder_link", "upper_arm_link", "forearm_link",
               "wrist_1_link", "wrist_2_link", "wrist_3_link"]

def main():
    joints = load_urdf(URDF)
    # 1. constant transform base_link <- DH base : at any q, DH frame0 is fixed; URDF 'base'
    #    (and 'base_link_inertia') are candidates.  Estimate it from q = 0 by aligning frame 6
    #    of DH with tool0, then verify over random configurations.
    q0 = np.zeros(6)
    U0 = urdf_fk(joints, dict(zip(ARM, q0)))
    T_bl_dh = U0["tool0"] @ np.linalg.inv(dh_frames(q0)[6])   # base_link <- DH0
    np.set_printoptions(precision=12, suppress=True)
    print("T(base_link <- DH base), estimated at q=0 from tool0 == DH frame 6:\n", T_bl_dh)
    for cand in ("base", "base_link_inertia"):
        print(f"  max |T - pose({cand})| = {np.abs(T_bl_dh - U0[cand]).max():.3e}")
    print("  Rz(pi) check: max |T - Rz(pi)| =", f"{np.abs(T_bl_dh - hom(rz(math.pi))).max():.3e}")

    rng = np.random.default_rng(0)
    cand_links = ["wrist_2_link", "wrist_3_link", "flange", "tool0", "ft_frame"]
    maxpos = {c: 0.0 for c in cand_links}
    max_rot_tool0 = 0.0
    max_frame_err = [0.0] * 6        # per DH frame i=1..6 vs URDF chain link i origin
    for _ in range(N):
        th = rng.uniform(-math.pi, math.pi, 6)  # same numbers fed to both: no per-joint offsets
        F = dh_frames(th)
        U = urdf_fk(joints, dict(zip(ARM, th)))
        p6 = F[6][:3, 3]
        for c in cand_links:
            pu = (np.linalg.inv(T_bl_dh) @ U[c])[:3, 3]     # URDF link origin in DH base frame
            maxpos[c] = max(maxpos[c], np.linalg.norm(pu - p6))
        Rt = (np.linalg.inv(T_bl_dh) @ U["tool0"])[:3, :3]
        max_rot_tool0 = max(max_rot_tool0, np.abs(Rt - F[6][:3, :3]).max())
        for i in range(6):
            pu = (np.linalg.inv(T_bl_dh) @ U[CHAIN_LINKS[i]])[:3, 3]
            max_frame_err[i] = max(max_frame_err[i], np.linalg.norm(pu - F[i + 1][:3, 3]))
    print(f"\n{N} random configurations, theta_i uniform in [-pi, pi], URDF q_i = DH theta_i:")
    for c in cand_links:
        print(f"  max |p6_DH - origin({c})| = {maxpos[c]:.3e} m")
    print(f"  max |R6_DH - R(tool0)| (elementwise) = {max_rot_tool0:.3e}")
    print("  per-frame origin error, DH frame i vs URDF chain link i (m):")
    for i in range(6):
        print(f"    frame {i+1} vs {CHAIN_LINKS[i]:15s}: {max_frame_err[i]:.3e}")

    # Which URDF link frames coincide with which DH frames (position only / full pose)?
    links = ["base_link", "base", "base_link_inertia"] + CHAIN_LINKS + ["ft_frame", "flange", "tool0"]
    perr = np.zeros((len(links), 7)); Rerr = np.zeros((len(links), 7))
    rng = np.random.default_rng(1)
    for _ in range(200):
        th = rng.uniform(-math.pi, math.pi, 6)
        F = dh_frames(th); U = urdf_fk(joints, dict(zip(ARM, th)))
        for a, l in enumerate(links):
            Tl = np.linalg.inv(T_bl_dh) @ U[l]
            for b in range(7):
                perr[a, b] = max(perr[a, b], np.linalg.norm(Tl[:3, 3] - F[b][:3, 3]))
                Rerr[a, b] = max(Rerr[a, b], np.abs(Tl[:3, :3] - F[b][:3, :3]).max())
    print("\nURDF link <-> DH frame coincidences over 200 configs (tol 1e-8):")
    for a, l in enumerate(links):
        pos = [b for b in range(7) if perr[a, b] < 1e-8]
        full = [b for b in range(7) if perr[a, b] < 1e-8 and Rerr[a, b] < 1e-8]
        print(f"  {l:18s} origin == DH frame(s) {pos}   full pose == DH frame(s) {full}")

if __name__ == "__main__":
    main()
