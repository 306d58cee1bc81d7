"""Chebyshev coefficients used by src/strain.rs for c(s) = cos(2*acos(s)/3) on s in [0, 1].

The strain kernel needs the largest eigenvalue of a symmetric 3x3 matrix without calling acos/cos (libm calls
stop the loop from vectorising). With r = det(B)/2 and s = sqrt((1+r)/2), cos(acos(r)/3) = c(s), which is
analytic on [0, 1] (the nearest singularity is at s = -1), so a degree-16 Chebyshev series in x = 2s - 1 is
accurate to about 2e-15. Run: python3 scripts/gen_strain_chebyshev.py
"""
import numpy as np
from numpy.polynomial import chebyshev as C

DEG = 16
k = np.arange(400)
x = np.cos(np.pi * (k + 0.5) / 400)
f = np.cos(2 * np.arccos((x + 1) / 2) / 3)
coef = C.chebfit(x, f, DEG)
xt = np.linspace(-1, 1, 400001)
err = np.max(np.abs(C.chebval(xt, coef) - np.cos(2 * np.arccos((xt + 1) / 2) / 3)))
print(f"// degree {DEG}, max abs error {err:.2e} on a 400001-point grid")
print("const CHEB: [f64; %d] = [" % (DEG + 1))
for v in coef:
    print(f"    {float(v)!r},")
print("];")
