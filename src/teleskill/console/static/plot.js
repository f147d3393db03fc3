// A tiny scrolling time-series plotter on a <canvas> (written for teleskill; no dependencies).
// ScrollPlot(canvas, {windowS, yMin, yMax, series: [{key, color}], hlines: [{y, color}]})
//   .push(t, {key: value|null})   add one sample (null leaves a gap)
//   .mark(t, color, label)        vertical marker (events)
//   .clear(), .draw()
"use strict";

class ScrollPlot {
  constructor(canvas, opts) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.windowS = opts.windowS || 20;
    this.yMin = opts.yMin ?? 0;
    this.yMax = opts.yMax ?? 1;
    this.series = opts.series || [];
    this.hlines = opts.hlines || [];
    this.clear();
  }

  clear() {
    this.t = [];
    this.values = {};
    for (const s of this.series) this.values[s.key] = [];
    this.marks = [];
    this.count = 0;  // samples received since the last clear (tests read it)
  }

  push(t, sample) {
    this.t.push(t);
    for (const s of this.series) {
      const v = sample[s.key];
      this.values[s.key].push(v === null || v === undefined || !isFinite(v) ? null : v);
    }
    this.count += 1;
    const keepFrom = t - 1.5 * this.windowS;
    let drop = 0;
    while (drop < this.t.length && this.t[drop] < keepFrom) drop++;
    if (drop > 0) {
      this.t.splice(0, drop);
      for (const s of this.series) this.values[s.key].splice(0, drop);
    }
    this.marks = this.marks.filter((m) => m.t >= keepFrom);
  }

  mark(t, color, label) {
    this.marks.push({ t, color, label });
  }

  draw() {
    const { ctx, canvas } = this;
    const ratio = window.devicePixelRatio || 1;  // draw at the displayed size: crisp text and lines
    const cw = Math.round(canvas.clientWidth * ratio), ch = Math.round(canvas.clientHeight * ratio);
    if (cw > 0 && ch > 0 && (canvas.width !== cw || canvas.height !== ch)) { canvas.width = cw; canvas.height = ch; }
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    const w = canvas.width / ratio, h = canvas.height / ratio;
    const left = 40, right = 10, top = 10, bottom = 22;
    const pw = w - left - right, ph = h - top - bottom;
    const tEnd = this.t.length ? this.t[this.t.length - 1] : 0;
    const tStart = Math.max(0, tEnd - this.windowS);
    const span = Math.max(this.windowS, 1e-6);
    const x = (t) => left + ((t - tStart) / span) * pw;
    const y = (v) => top + (1 - (v - this.yMin) / (this.yMax - this.yMin)) * ph;

    ctx.fillStyle = "#14171c";
    ctx.fillRect(0, 0, w, h);
    ctx.strokeStyle = "#2c323b";
    ctx.fillStyle = "#8a929e";
    ctx.font = "11px sans-serif";
    ctx.lineWidth = 1;
    for (let k = 0; k <= 4; k++) {  // horizontal grid and y labels
      const v = this.yMin + (k / 4) * (this.yMax - this.yMin);
      ctx.beginPath(); ctx.moveTo(left, y(v)); ctx.lineTo(w - right, y(v)); ctx.stroke();
      ctx.fillText(v.toFixed(2), 4, y(v) + 4);
    }
    const step = span > 30 ? 10 : 5;  // vertical grid and time labels
    for (let tt = Math.ceil(tStart / step) * step; tt <= tStart + span; tt += step) {
      ctx.beginPath(); ctx.moveTo(x(tt), top); ctx.lineTo(x(tt), top + ph); ctx.stroke();
      ctx.fillText(tt.toFixed(0) + " s", x(tt) - 8, h - 6);
    }
    for (const l of this.hlines) {
      ctx.save(); ctx.setLineDash([6, 4]); ctx.strokeStyle = l.color;
      ctx.beginPath(); ctx.moveTo(left, y(l.y)); ctx.lineTo(w - right, y(l.y)); ctx.stroke();
      ctx.restore();
    }
    this.marks.forEach((m, i) => {
      if (m.t < tStart) return;
      ctx.strokeStyle = m.color; ctx.fillStyle = m.color; ctx.lineWidth = 2;
      ctx.beginPath(); ctx.moveTo(x(m.t), top); ctx.lineTo(x(m.t), top + ph); ctx.stroke();
      if (m.label) ctx.fillText(m.label, x(m.t) + 3, top + 11 + 13 * (i % 3));  // stagger close labels
    });
    ctx.save();
    ctx.beginPath(); ctx.rect(left, top, pw, ph); ctx.clip();
    for (const s of this.series) {
      const vals = this.values[s.key];
      ctx.strokeStyle = s.color; ctx.lineWidth = 2;
      ctx.beginPath();
      let pen = false;
      for (let i = 0; i < this.t.length; i++) {
        const v = vals[i];
        if (v === null || this.t[i] < tStart - 1) { pen = false; continue; }
        if (pen) ctx.lineTo(x(this.t[i]), y(v)); else ctx.moveTo(x(this.t[i]), y(v));
        pen = true;
      }
      ctx.stroke();
    }
    ctx.restore();
  }
}

window.ScrollPlot = ScrollPlot;
