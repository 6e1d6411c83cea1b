"""Stepping the model from your own Python loop: a quarter of a truck (one axle's share of
the sprung mass on the rig spring) dropped 30 mm onto the spring, integrated in Python, the
spring stepped one millisecond at a time with the deflection as its input and the force as
its output — the same step the 1 kHz loop takes.

    python examples/python/own_loop.py

For whole arrays of inputs ``Model.run`` steps in Rust and is 30× and more faster; a loop in
Python is for what only Python knows between steps.
"""

import leafhil

MASS_KG = 5000.0  # the sprung mass on one spring: its design load / g
G = 9.81


def main():
    m = leafhil.Model("config/rig_spring.toml")
    dt = m.step_s
    fz = m.output_names.index("z.fz_n")
    # Displacement control of the vertical axis (the default). The mass's height x from the
    # design position, up positive; the spring's z is its compression, so z = -x.
    x, v = 30.0e-3, 0.0  # m, m/s: lifted 30 mm (the spring extended) and let go
    peak = 0.0
    for k in range(1500):
        f = m.step({"z.z_mm": -x * 1e3})[fz]  # N, the spring's push up on the mass
        a = (f - MASS_KG * G) / MASS_KG
        v += a * dt  # semi-implicit Euler: velocity first
        x += v * dt
        peak = max(peak, f)
        if k % 100 == 0:
            print(f"t = {k * dt:5.2f} s  x = {x * 1e3:7.2f} mm  Fz = {f:9.1f} N")
    print(f"peak force {peak:.0f} N; after 1.5 s the "
          f"mass is at x = {x * 1e3:.2f} mm, the spring's friction holding it off the design "
          f"position")


if __name__ == "__main__":
    main()
