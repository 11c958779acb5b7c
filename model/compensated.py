"""Error-free products and differences for the few places where the physics
subtracts nearly equal numbers (docs/physics.md, hard cases).

``Ds² − C_d·D²`` (the orifice nearly as wide as the silo) and ``D − k·d`` (a
nearly clogged dry orifice) lose every digit the two terms share when written
naively.  Dekker's two-product keeps the rounding error of each product, so the
difference is correct to a few ulps however close the terms are.
"""

_SPLITTER = 134217729.0  # 2**27 + 1, Veltkamp's constant for float64


def _split(a):
    c = _SPLITTER * a
    high = c - (c - a)
    return high, a - high


def two_product(a, b):
    """``(p, e)`` with ``p = fl(a·b)`` and ``p + e == a·b`` exactly."""
    p = a * b
    a_hi, a_lo = _split(a)
    b_hi, b_lo = _split(b)
    e = ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo
    return p, e


def difference_of_products(x, y, u, v):
    """``x·y − u·v`` to a few ulps of the result, elementwise."""
    p, ep = two_product(x, y)
    q, eq = two_product(u, v)
    return (p - q) + (ep - eq)


def square_minus_scaled_square(x, c, y):
    """``x² − c·y²`` to a few ulps of the result, elementwise."""
    p, ep = two_product(x, x)
    yy, eyy = two_product(y, y)
    q, eq = two_product(c, yy)
    return (p - q) + (ep - eq - c * eyy)
