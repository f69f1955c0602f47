// The transfer-function editor: an opacity curve of control points plus Gaussian bumps, drawn over the
// field's histogram and the colormap. Positions are s in [0, 1] along the TF's axis (linear or log10 of
// the value between vmin and vmax), as in the scene schema.
//
// Mouse: drag a point to move it; click empty space to add a point; double-click (or right-click) a point
// to delete it. A bump has a handle at its peak (drag: centre and height) and one at centre + width
// (drag: width). Every edit calls onChange with {opacity, gaussians}, throttled to one call per frame.

const PAD = { left: 8, right: 8, top: 8, bottom: 18 };
const HIT = 7; // pixels

export class TransferEditor {
  constructor(canvas, onChange) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.onChange = onChange;
    this.opacity = [[0, 0], [1, 1]];
    this.gaussians = [];
    this.colors = ["#000000", "#ffffff"];
    this.histogram = null;
    this.logCounts = true;
    this.drag = null;
    this.pending = false;
    canvas.addEventListener("pointerdown", (e) => this.pointerDown(e));
    canvas.addEventListener("pointermove", (e) => this.pointerMove(e));
    canvas.addEventListener("pointerup", () => { this.drag = null; });
    canvas.addEventListener("dblclick", (e) => this.remove(e));
    canvas.addEventListener("contextmenu", (e) => { e.preventDefault(); this.remove(e); });
  }

  // The editor shows transfer function `tf` (a scene TransferFunction) and histogram `hist`.
  load(tf, hist, colors) {
    this.opacity = tf.opacity.map((p) => [...p]);
    this.gaussians = tf.gaussians.map((g) => [...g]);
    if (colors) this.colors = colors;
    this.histogram = hist;
    this.draw();
  }

  // ---------------------------------------------------------------- geometry
  toX(s) { return PAD.left + s * (this.canvas.width - PAD.left - PAD.right); }
  toY(a) { return this.canvas.height - PAD.bottom - Math.min(1, a) * (this.canvas.height - PAD.top - PAD.bottom); }
  fromEvent(e) {
    const r = this.canvas.getBoundingClientRect();
    const x = ((e.clientX - r.left) * this.canvas.width) / r.width;
    const y = ((e.clientY - r.top) * this.canvas.height) / r.height;
    const s = (x - PAD.left) / (this.canvas.width - PAD.left - PAD.right);
    const a = (this.canvas.height - PAD.bottom - y) / (this.canvas.height - PAD.top - PAD.bottom);
    return { x, y, s: clamp(s, 0, 1), a: clamp(a, 0, 1) };
  }

  // The handle under the pointer: {kind: "point"|"peak"|"width", index}.
  hit(p) {
    const near = (x, y) => Math.hypot(p.x - x, p.y - y) <= HIT;
    for (let i = 0; i < this.gaussians.length; i++) {
      const [c, w, h] = this.gaussians[i];
      if (near(this.toX(c), this.toY(h))) return { kind: "peak", index: i };
      if (near(this.toX(Math.min(1, c + w)), this.toY(h * Math.exp(-0.5)))) return { kind: "width", index: i };
    }
    for (let i = 0; i < this.opacity.length; i++) {
      if (near(this.toX(this.opacity[i][0]), this.toY(this.opacity[i][1]))) return { kind: "point", index: i };
    }
    return null;
  }

  // ---------------------------------------------------------------- editing
  pointerDown(e) {
    if (e.button !== 0) return;
    this.canvas.setPointerCapture(e.pointerId);
    const p = this.fromEvent(e);
    let h = this.hit(p);
    if (!h) {
      this.opacity.push([p.s, p.a]);
      this.opacity.sort((u, v) => u[0] - v[0]);
      h = { kind: "point", index: this.opacity.findIndex((q) => q[0] === p.s && q[1] === p.a) };
      this.changed();
    }
    this.drag = h;
  }

  pointerMove(e) {
    if (!this.drag) {
      this.canvas.style.cursor = this.hit(this.fromEvent(e)) ? "move" : "crosshair";
      return;
    }
    const p = this.fromEvent(e);
    const d = this.drag;
    if (d.kind === "point") {
      const pts = this.opacity;
      const lo = d.index > 0 ? pts[d.index - 1][0] : 0;
      const hi = d.index < pts.length - 1 ? pts[d.index + 1][0] : 1;
      pts[d.index] = [clamp(p.s, lo, hi), p.a];
    } else if (d.kind === "peak") {
      const g = this.gaussians[d.index];
      this.gaussians[d.index] = [p.s, g[1], p.a];
    } else {
      const g = this.gaussians[d.index];
      this.gaussians[d.index] = [g[0], Math.max(0.002, p.s - g[0]), g[2]];
    }
    this.changed();
  }

  remove(e) {
    const h = this.hit(this.fromEvent(e));
    if (!h) return;
    if (h.kind === "point") {
      if (this.opacity.length <= 2) return; // a curve needs two points
      this.opacity.splice(h.index, 1);
    } else {
      this.gaussians.splice(h.index, 1);
    }
    this.drag = null;
    this.changed();
  }

  addGaussian(centre = 0.5, width = 0.05, height = 0.8) {
    this.gaussians.push([centre, width, height]);
    this.changed();
  }

  setGaussian(index, values) {
    this.gaussians[index] = values;
    this.changed();
  }

  changed() {
    this.draw();
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.onChange({ opacity: this.opacity, gaussians: this.gaussians });
    });
  }

  // ---------------------------------------------------------------- drawing
  opacityAt(s) {
    const pts = this.opacity;
    let a = pts[0][1];
    if (s >= pts[pts.length - 1][0]) a = pts[pts.length - 1][1];
    for (let i = 1; i < pts.length; i++) {
      const [s0, a0] = pts[i - 1];
      const [s1, a1] = pts[i];
      if (s >= s0 && s <= s1) { a = s1 > s0 ? a0 + ((a1 - a0) * (s - s0)) / (s1 - s0) : a1; break; }
    }
    for (const [c, w, h] of this.gaussians) a += h * Math.exp(-0.5 * ((s - c) / w) ** 2);
    return a;
  }

  draw() {
    const { ctx, canvas } = this;
    const w = canvas.width;
    const h = canvas.height;
    ctx.clearRect(0, 0, w, h);
    ctx.fillStyle = "#181818";
    ctx.fillRect(0, 0, w, h);
    // The colormap along the bottom edge.
    const strip = ctx.createLinearGradient(this.toX(0), 0, this.toX(1), 0);
    this.colors.forEach((c, i) => strip.addColorStop(i / (this.colors.length - 1), c));
    ctx.fillStyle = strip;
    ctx.fillRect(this.toX(0), h - PAD.bottom + 4, this.toX(1) - this.toX(0), PAD.bottom - 6);
    // The histogram behind the curve.
    if (this.histogram && this.histogram.counts.length) {
      const counts = this.histogram.counts.map((c) => (this.logCounts ? Math.log1p(c) : c));
      const top = Math.max(...counts) || 1;
      const bw = (this.toX(1) - this.toX(0)) / counts.length;
      ctx.fillStyle = "#3a4a5a";
      counts.forEach((c, i) => {
        const y = this.toY(c / top);
        ctx.fillRect(this.toX(0) + i * bw, y, Math.max(1, bw - 0.5), this.toY(0) - y);
      });
    }
    // The opacity curve (points + bumps), filled.
    ctx.beginPath();
    ctx.moveTo(this.toX(0), this.toY(0));
    for (let i = 0; i <= 200; i++) ctx.lineTo(this.toX(i / 200), this.toY(this.opacityAt(i / 200)));
    ctx.lineTo(this.toX(1), this.toY(0));
    ctx.fillStyle = "rgba(255,255,255,0.12)";
    ctx.fill();
    ctx.strokeStyle = "#eee";
    ctx.lineWidth = 1.5;
    ctx.stroke();
    // Handles.
    ctx.fillStyle = "#ffcc33";
    for (const [s, a] of this.opacity) dot(ctx, this.toX(s), this.toY(a));
    for (const [c, gw, gh] of this.gaussians) {
      ctx.fillStyle = "#33ccff";
      dot(ctx, this.toX(c), this.toY(gh));
      ctx.fillStyle = "#1e7fa0";
      dot(ctx, this.toX(Math.min(1, c + gw)), this.toY(gh * Math.exp(-0.5)));
    }
  }
}

function dot(ctx, x, y) {
  ctx.beginPath();
  ctx.arc(x, y, 4, 0, 2 * Math.PI);
  ctx.fill();
}

function clamp(v, lo, hi) {
  return Math.min(hi, Math.max(lo, v));
}
