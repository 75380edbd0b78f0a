// SPDX-License-Identifier: BSD-3-Clause
// The scrolling plot of the panel: tip error (mm, left axis) and chi (%,
// right axis, 0..100) over the last `spanS` seconds, drawn on a 2D canvas.

export class ScrollingPlot {
  constructor(canvas, spanS = 10) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d');
    this.spanS = spanS;
    this.points = [];  // {t, errorMm (or null), chiPct (or null)}
  }

  add(t, errorMm, chiPct) {
    // Time ran backwards: a restarted view (its clock starts at 0); start over.
    if (this.points.length > 0 && t < this.points[this.points.length - 1].t) this.points.length = 0;
    this.points.push({ t, errorMm, chiPct });
    while (this.points.length > 0 && this.points[0].t < t - this.spanS) this.points.shift();
  }

  draw(now) {
    const { ctx, canvas } = this;
    const w = canvas.width, h = canvas.height, left = 34, right = 30, top = 8, bottom = 16;
    ctx.clearRect(0, 0, w, h);
    const errors = this.points.map((p) => p.errorMm).filter((e) => e !== null);
    // The error axis: a round top above the largest error shown (at least 1 mm).
    const maxErr = niceCeil(Math.max(1, ...errors));
    const x = (t) => left + (w - left - right) * (1 - (now - t) / this.spanS);
    const yErr = (e) => top + (h - top - bottom) * (1 - Math.min(e, maxErr) / maxErr);
    const yChi = (c) => top + (h - top - bottom) * (1 - c / 100);
    ctx.strokeStyle = '#2a3038';
    ctx.fillStyle = '#8d99a6';
    ctx.font = '10px monospace';
    for (let i = 0; i <= 4; ++i) {
      const y = top + (h - top - bottom) * i / 4;
      ctx.beginPath(); ctx.moveTo(left, y); ctx.lineTo(w - right, y); ctx.stroke();
      ctx.fillText((maxErr * (1 - i / 4)).toFixed(maxErr < 4 ? 1 : 0), 2, y + 3);
      ctx.fillText(`${100 - 25 * i}`, w - right + 4, y + 3);
    }
    ctx.fillText('tip error mm', left, h - 3);
    ctx.fillText(`chi % (last ${this.spanS} s)`, w - right - 120, h - 3);
    this.line((p) => p.errorMm, x, yErr, '#ff6b6b');
    this.line((p) => p.chiPct, x, yChi, '#c792ea');
  }

  line(value, x, y, colour) {
    const { ctx } = this;
    ctx.strokeStyle = colour;
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    let pen = false;
    for (const p of this.points) {
      const v = value(p);
      if (v === null || !Number.isFinite(v)) { pen = false; continue; }
      if (pen) ctx.lineTo(x(p.t), y(v)); else ctx.moveTo(x(p.t), y(v));
      pen = true;
    }
    ctx.stroke();
    ctx.lineWidth = 1;
  }
}

function niceCeil(v) {
  const step = 10 ** Math.floor(Math.log10(v));
  for (const m of [1, 2, 5, 10]) if (v <= m * step) return m * step;
  return 10 * step;
}
