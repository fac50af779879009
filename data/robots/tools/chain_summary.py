#!/usr/bin/env python3
"""Emit markdown joint/link tables for URDF files (direct <robot> children only)."""
import sys, xml.etree.ElementTree as ET

def summarize(path):
    r = ET.parse(path).getroot()
    links = {l.get("name"): l for l in r.findall("link")}
    joints = r.findall("joint")
    by_parent = {}
    children = set()
    for j in joints:
        by_parent.setdefault(j.find("parent").get("link"), []).append(j)
        children.add(j.find("child").get("link"))
    roots = [l for l in links if l not in children]
    out = [f"Root link: `{roots}`; joints: {len(joints)}; links: {len(links)}; "
           f"movable: {sum(j.get('type') != 'fixed' for j in joints)}\n",
           "| # | joint | type | parent → child | origin xyz | origin rpy | axis | limit lower / upper / velocity / effort |",
           "|---|---|---|---|---|---|---|---|"]
    order = []
    def dfs(l, depth):
        for j in by_parent.get(l, []):
            order.append(j); dfs(j.find("child").get("link"), depth + 1)
    for rt in roots: dfs(rt, 0)
    for k, j in enumerate(order, 1):
        o = j.find("origin"); a = j.find("axis"); lim = j.find("limit")
        xyz = " ".join((o.get("xyz") or "(0 0 0)").split()) if o is not None else "(none)"
        rpy = " ".join((o.get("rpy") or "(0 0 0)").split()) if o is not None else "(none)"
        ax = a.get("xyz") if a is not None else "(default 1 0 0)"
        if lim is None: lt = "(no `<limit>`)"
        else: lt = " / ".join(lim.get(x, "—") for x in ("lower", "upper", "velocity", "effort"))
        out.append(f"| {k} | `{j.get('name')}` | {j.get('type')} | `{j.find('parent').get('link')}` → "
                   f"`{j.find('child').get('link')}` | {xyz} | {rpy} | {ax} | {lt} |")
    out += ["", "| link | inertial | mass | inertial origin xyz / rpy | ixx ixy ixz iyy iyz izz |", "|---|---|---|---|---|"]
    for name, l in links.items():
        i = l.find("inertial")
        if i is None:
            out.append(f"| `{name}` | no | | | |"); continue
        m = i.find("mass").get("value"); o = i.find("origin")
        oxyz = " ".join(o.get("xyz", "0 0 0").split()) if o is not None else "(none)"
        orpy = " ".join(o.get("rpy", "0 0 0").split()) if o is not None else "(none)"
        t = i.find("inertia")
        iv = " ".join(t.get(x) for x in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
        out.append(f"| `{name}` | yes | {m} | {oxyz} / {orpy} | {iv} |")
    others = sorted({c.tag for c in r} - {"link", "joint"})
    counts = {t: len(r.findall(t)) for t in others}
    out.append(f"\nOther top-level elements: {counts if counts else 'none'}")
    return "\n".join(out)

if __name__ == "__main__":
    for p in sys.argv[1:]:
        print(f"#### `{p}`\n"); print(summarize(p)); print()
