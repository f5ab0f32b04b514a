"""Tables from a sweep folder (argument 1, default /tmp/charts/sweep): per volume and mode, each
renderer's fastest row within RMSE 1/255 and p99 4/255 of its own converged image; int4
(integral_error 0.004) also against vkvol's. Run from the repository root, beside ../shared."""
import importlib.util, os, re, sys
spec = importlib.util.spec_from_file_location("sweep", "../shared/peers/sweep.py")
sw = importlib.util.module_from_spec(spec); spec.loader.exec_module(sw)
D = sys.argv[1] if len(sys.argv) > 1 else "/tmp/charts/sweep"
vols = ["vismale", "engine", "lobster", "daisy", "bucky"]
out = []
for mode in ["dvr", "shade"]:
    out.append(f"\n### {'DVR' if mode == 'dvr' else 'Shaded DVR'}\n")
    out.append("| volume | VTK GPU | VTK CPU | vkvol | vkvol integral_error 0.004 | fastest VTK / fastest vkvol |")
    out.append("| --- | --- | --- | --- | --- | --- |")
    for v in vols:
        txt = f"{D}/{v}_{mode}.txt"
        if not os.path.exists(txt):
            out.append(f"| {v} | not run (deadline) | | | | |"); continue
        rows = {}
        for l in open(txt):
            m = re.match(r"(\S+)\s+([\d.]+)\s+([\d.nan]+)\s+([\d.]+)\s+(\d+)\s+(\d+)", l)
            if m:
                n, sd, ms, rmse, p99, mx = m.groups()
                rows.setdefault(n, []).append((float(sd), float(ms), float(rmse), float(p99)))
        d = f"{D}/{v}_{mode}"
        ref = f"{d}/vkvol_{mode}_0.125.png"
        if "int4" in rows and os.path.exists(ref):
            r = sw.read_png(ref)
            rows["int4"] = [(sd, ms, *sw.errors(sw.read_png(f"{d}/int4_{mode}_{sd:g}.png"), r)[:2]) for sd, ms, _, _ in rows["int4"]]
        best = {}
        cells = []
        for n in ["vtk-gpu", "vtk-cpu", "vkvol", "int4"]:
            ok = [x for x in rows.get(n, []) if x[2] <= 1.0 and x[3] <= 4.0]
            if n not in rows:
                cells.append("not run" if os.path.exists(txt) else "-"); continue
            if not ok:
                b = min(rows[n], key=lambda x: x[2])
                cells.append(f"none (best {b[2]:.2f}/255 at {b[0]:g} mm)"); continue
            b = min(ok, key=lambda x: x[1]); best[n] = b[1]
            start = "from " if n == "int4" else ""
            cells.append(f"{b[1]:.0f} ms ({start}{b[0]:g} mm; {b[2]:.2f} / {b[3]:.0f})")
        vtk = [best[k] for k in ("vtk-gpu", "vtk-cpu") if k in best]
        vks = [best[k] for k in ("vkvol", "int4") if k in best]
        vk = min(vks) if vks else None
        ratio = f"{min(vtk) / vk:.2f}x" if vtk and vk else "-"
        out.append(f"| {v} | " + " | ".join(cells) + f" | {ratio} |")
print("\n".join(out))
