// Unsigned 64-bit integers as uvec2(low, high) words: the VOM's exact accumulators.
uvec2 add64(uvec2 a, uvec2 b) {
    uint carry;
    uint lo = uaddCarry(a.x, b.x, carry);
    return uvec2(lo, a.y + b.y + carry);
}

uvec2 sub64(uvec2 a, uvec2 b) {
    uint borrow;
    uint lo = usubBorrow(a.x, b.x, borrow);
    return uvec2(lo, a.y - b.y - borrow);
}

float to_float(uvec2 a) {
    return float(a.y) * 4294967296.0 + float(a.x);
}

// Sum over rows y0..y1-1, cols x0..x1-1 of a padded table: four lookups, exact in integers
// (wrap-around cancels), then one rounding to float.
#define BOX64(sat, idx, c, y0, x0, y1, x1) \
    sub64(add64(sat[idx(y1, x1, c)], sat[idx(y0, x0, c)]), \
          add64(sat[idx(y0, x1, c)], sat[idx(y1, x0, c)]))
