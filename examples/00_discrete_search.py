"""00: discrete Active Area Search on the bundled phantom, no robot (the search core alone).

    python examples/00_discrete_search.py
"""
import palpation as pp

phantom = pp.Phantom.load("2tumors")                       # 78 x 84 mm measured stiffness map
res = pp.run_search(phantom, algorithm="aas", mode="discrete", budget=30, seed=0)

print(f"{len(res.values)} probes, region recall {res.recall[-1]:.2f}, precision {res.precision[-1]:.2f}, "
      f"{res.robot_time:.0f} s of (simulated) robot time")
for n in (10, 20, 30):
    print(f"  recall after {n:2d} probes: {res.recall[n - 1]:.2f}")
print("first probes (mm):", (res.points[:5] * 1e3).round(1).tolist())
