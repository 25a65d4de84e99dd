"""Writes polytrope_n3.data: an n = 3 polytrope of 1 M_sun, 1 R_sun in the layout of a MESA
profile*.data file (cgs, rows from the surface to the centre), for StarSPH's reader tests.

Independent of the Rust code: its own RK4 Lane-Emden integration, its own cgs arithmetic.
Run: python3 make_mesa_polytrope.py  (standard library only)."""
import math

G = 6.674e-8          # cm^3 g^-1 s^-2
MSUN = 1.9891e33      # g
RSUN = 6.9599e10      # cm
N_INDEX = 3.0
ROWS = 200


def lane_emden(n, h=1e-4):
    """(xi, theta, dtheta) samples from the series start to the first zero (linear end)."""
    x = 1e-3
    t = 1 - x * x / 6 + n * x ** 4 / 120
    d = -x / 3 + n * x ** 3 / 30
    f = lambda x, t, d: (d, -max(t, 0.0) ** n - 2 * d / x)
    out = [(0.0, 1.0, 0.0), (x, t, d)]
    while True:
        k1 = f(x, t, d)
        k2 = f(x + h / 2, t + h / 2 * k1[0], d + h / 2 * k1[1])
        k3 = f(x + h / 2, t + h / 2 * k2[0], d + h / 2 * k2[1])
        k4 = f(x + h, t + h * k3[0], d + h * k3[1])
        tn = t + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        dn = d + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        if tn <= 0:
            xi1 = x - t / d  # linear extrapolation over the last (tiny) step
            out.append((xi1, 0.0, d))
            return out
        x, t, d = x + h, tn, dn
        out.append((x, t, d))


def interp(samples, xi):
    lo, hi = 0, len(samples) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if samples[mid][0] <= xi:
            lo = mid
        else:
            hi = mid
    (x0, t0, d0), (x1, t1, d1) = samples[lo], samples[hi]
    w = (xi - x0) / (x1 - x0)
    return t0 + w * (t1 - t0), d0 + w * (d1 - d0)


def main():
    n = N_INDEX
    s = lane_emden(n)
    xi1, dtheta1 = s[-1][0], s[-1][2]
    alpha = RSUN / xi1
    rho_c = MSUN * xi1 / (4 * math.pi * RSUN ** 3 * (-dtheta1))
    k = 4 * math.pi * G * alpha ** 2 * rho_c ** (1 - 1 / n) / (n + 1)
    rows = []
    for i in range(ROWS):
        xi = xi1 * (0.004 + 0.995 * i / (ROWS - 1))
        theta, dtheta = interp(s, xi)
        rho = rho_c * theta ** n
        p = k * rho_c ** (1 + 1 / n) * theta ** (n + 1)
        m = 4 * math.pi * alpha ** 3 * rho_c * (-xi * xi * dtheta)
        r = alpha * xi
        rows.append((m / MSUN, math.log10(r / RSUN), r / RSUN, math.log10(rho), rho, math.log10(p), p))
    rows.reverse()  # MESA: zone 1 is the surface
    hnames = ["version_number", "model_number", "num_zones", "star_age", "star_mass", "photosphere_r", "Teff"]
    hvalues = ['"n3-polytrope"', "1", str(ROWS), "0.0000000000000000E+00", "1.0000000000000000E+00",
               "%.16E" % rows[0][2], "5.7720000000000000E+03"]
    cnames = ["zone", "mass", "logR", "radius", "logRho", "rho", "logP", "pressure"]
    w = 40
    with open("polytrope_n3.data", "w") as f:
        f.write("".join("%*d" % (w, i + 1) for i in range(len(hnames))) + "\n")
        f.write("".join("%*s" % (w, x) for x in hnames) + "\n")
        f.write("".join("%*s" % (w, x) for x in hvalues) + "\n")
        f.write("\n")
        f.write("".join("%*d" % (w, i + 1) for i in range(len(cnames))) + "\n")
        f.write("".join("%*s" % (w, x) for x in cnames) + "\n")
        for z, row in enumerate(rows):
            f.write("%*d" % (w, z + 1) + "".join("%*.16E" % (w, x) for x in row) + "\n")
    print("xi1 = %.6f, rho_c = %.6e g/cm3, P_c = %.6e dyn/cm2, K = %.6e" % (xi1, rho_c, k * rho_c ** (4 / 3), k))


if __name__ == "__main__":
    main()
