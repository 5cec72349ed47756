// Labels that never overlap: the view's member labels (CSS2DRenderer puts each one above
// its car) are moved apart after every render. Pure (rectangles in, offsets out), so node
// tests it (tests/studio/unit.mjs); viewer.js applies the offsets.

/** Whether two rectangles {left, top, right, bottom} overlap, with a gap between them. */
export function overlaps(a, b, gap = 0) {
  return a.left < b.right + gap && b.left < a.right + gap
    && a.top < b.bottom + gap && b.top < a.bottom + gap;
}

const shifted = (r, dy) => ({ left: r.left, right: r.right, top: r.top + dy, bottom: r.bottom + dy });

/**
 * Vertical offsets that leave no two labels overlapping. Left to right, each label stays
 * where it is when it is clear of the ones placed before it, else it is lifted just above
 * the one it would cover (again, until it is clear); one lifted past the top of the
 * bounds is put below them instead. Labels only move up or down, so each stays over its car.
 * @param {Array<{left: number, top: number, right: number, bottom: number}>} rects
 * @param {{top: number}|null} bounds the view's rectangle (null: no limit)
 * @param {number} gap pixels kept between two labels
 * @returns {number[]} dy per rectangle, in the order given
 */
export function separate(rects, bounds = null, gap = 2) {
  const order = rects.map((r, i) => i).sort((i, j) => rects[i].left - rects[j].left || i - j);
  const placed = [];
  const dy = new Array(rects.length).fill(0);
  const settle = (r, up) => {
    let d = 0;
    // each pass moves it strictly further (a rounding tie counts as clear), past at most
    // every placed label once
    for (let moved = true, passes = 0; moved && passes <= placed.length; passes += 1) {
      moved = false;
      for (const p of placed) {
        if (!overlaps(shifted(r, d), p, gap)) continue;
        const next = up ? p.top - gap - r.bottom : p.bottom + gap - r.top;
        if (up ? next < d : next > d) {
          d = next;
          moved = true;
        }
      }
    }
    return d;
  };
  for (const i of order) {
    const r = rects[i];
    let d = settle(r, true);
    if (bounds && r.top + d < bounds.top) d = settle(r, false);
    dy[i] = d;
    placed.push(shifted(r, d));
  }
  return dy;
}
