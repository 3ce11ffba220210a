#!/usr/bin/env python3
"""Writes scenes/meshes/figurine.obj: a closed statuette (a surface of revolution: base, body, neck,
head) for the burning cloth of the paper's Fig. 14, which drapes cloth over an armadillo figurine we
cannot ship. Y up, standing on y = 0, 0.5 m tall. Run from the repository root."""
import math

# (radius, height) profile from the bottom pole to the top pole, metres.
PROFILE = [(0.0, 0.0), (0.16, 0.0), (0.16, 0.03), (0.12, 0.05), (0.10, 0.10), (0.11, 0.18),
           (0.12, 0.25), (0.10, 0.31), (0.06, 0.34), (0.05, 0.36)]
HEAD_CENTRE, HEAD_RADIUS = 0.42, 0.08
SEGMENTS = 48


def profile():
    pts = list(PROFILE)
    # The head: a sphere cap from the neck up to the top pole.
    a0 = math.asin(max(-1.0, min(1.0, (0.36 - HEAD_CENTRE) / HEAD_RADIUS)))
    for k in range(1, 13):
        a = a0 + (math.pi / 2 - a0) * k / 12
        pts.append((HEAD_RADIUS * math.cos(a), HEAD_CENTRE + HEAD_RADIUS * math.sin(a)))
    pts[-1] = (0.0, HEAD_CENTRE + HEAD_RADIUS)
    return pts


def main():
    pts = profile()
    verts, faces, rings = [], [], []
    for r, y in pts:
        if r == 0.0:
            rings.append([len(verts)])
            verts.append((0.0, y, 0.0))
            continue
        ring = []
        for s in range(SEGMENTS):
            t = 2 * math.pi * s / SEGMENTS
            ring.append(len(verts))
            verts.append((r * math.cos(t), y, r * math.sin(t)))
        rings.append(ring)
    for a, b in zip(rings, rings[1:]):
        for s in range(SEGMENTS):
            n = (s + 1) % SEGMENTS
            # Counter-clockwise seen from outside (outward normals; the ring runs from +x toward +z).
            if len(a) == 1:
                faces.append((a[0], b[s], b[n]))
            elif len(b) == 1:
                faces.append((a[s], b[0], a[n]))
            else:
                faces.append((a[s], b[n], a[n]))
                faces.append((a[s], b[s], b[n]))
    with open("scenes/meshes/figurine.obj", "w") as f:
        f.write("# A statuette for scenes/paper/burning_cloth_figure.json (scripts/make_figurine.py)\n")
        for v in verts:
            f.write("v %.5f %.5f %.5f\n" % v)
        for t in faces:
            f.write("f %d %d %d\n" % (t[0] + 1, t[1] + 1, t[2] + 1))


if __name__ == "__main__":
    main()
