// The live speed plot: measured (solid) and commanded (dashed) speed over the last few seconds,
// drawn with the 2D canvas API.

const WINDOW_S = 10;

// Samples of one character, oldest first; times in seconds on the page's clock.
export class SpeedHistory {
  constructor() {
    this.t = [];
    this.measured = [];
    this.commanded = [];
  }

  push(t, measured, commanded) {
    this.t.push(t);
    this.measured.push(measured);
    this.commanded.push(commanded);
    // Drop what has scrolled out, in one splice rather than one shift per frame.
    let old = 0;
    while (old < this.t.length && this.t[old] < t - WINDOW_S) old++;
    if (old > 0) {
      this.t.splice(0, old);
      this.measured.splice(0, old);
      this.commanded.splice(0, old);
    }
  }
}

export class SpeedPlot {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    // Draw at the screen's pixel density so that the lines and labels stay sharp.
    const ratio = window.devicePixelRatio || 1;
    this.width = canvas.width;
    this.height = canvas.height;
    canvas.style.width = `${this.width}px`;
    canvas.style.height = `${this.height}px`;
    canvas.width = Math.round(this.width * ratio);
    canvas.height = Math.round(this.height * ratio);
    this.ctx.scale(ratio, ratio);
    this.range = [0, 2];
    this.colour = "#e0e0e0";
  }

  // The speed axis covers at least `range` (the hello's speed_range), padded a little.
  setRange(lo, hi) {
    const pad = 0.25 * (hi - lo) || 0.5;
    this.range = [Math.max(0, lo - pad), hi + pad];
  }

  draw(history, now) {
    const { ctx, width, height } = this;
    const left = 44, right = 6, top = 8, bottom = 18;
    const w = width - left - right, h = height - top - bottom;
    let [lo, hi] = this.range;
    if (history) {
      // Grow the axis rather than clip a sample outside the expected range.
      for (const series of [history.measured, history.commanded]) {
        for (const v of series) {
          if (v === null) continue;
          lo = Math.min(lo, v);
          hi = Math.max(hi, v);
        }
      }
    }
    const x = (t) => left + w * (1 - (now - t) / WINDOW_S);
    const y = (v) => top + h * (1 - (v - lo) / (hi - lo));

    ctx.clearRect(0, 0, width, height);
    ctx.font = "10px system-ui, sans-serif";
    ctx.lineWidth = 1;

    // Horizontal grid lines and their speeds, every 0.25 or 0.5 m/s: three or four of them.
    const step = hi - lo < 1.5 ? 0.25 : 0.5;
    ctx.fillStyle = "rgba(255,255,255,0.6)";
    ctx.strokeStyle = "rgba(255,255,255,0.12)";
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) {
      ctx.beginPath();
      ctx.moveTo(left, y(v));
      ctx.lineTo(left + w, y(v));
      ctx.stroke();
      ctx.fillText(v.toFixed(2), left - 4, y(v));
    }
    ctx.save();
    ctx.translate(7, top + h / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center";
    ctx.fillText("m/s", 0, 0);
    ctx.restore();
    ctx.textBaseline = "alphabetic";
    ctx.textAlign = "left";
    ctx.fillText(`−${WINDOW_S} s`, left, height - 4);
    ctx.textAlign = "right";
    ctx.fillText("now", left + w, height - 4);

    if (!history) return;
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, w, h);
    ctx.clip();
    ctx.lineWidth = 1.5;
    ctx.strokeStyle = "rgba(255,255,255,0.85)";
    ctx.setLineDash([5, 4]);
    this.line(history.t, history.commanded, x, y);
    ctx.strokeStyle = this.colour;
    ctx.setLineDash([]);
    this.line(history.t, history.measured, x, y);
    ctx.restore();
  }

  // One polyline, broken wherever a value is unknown (null).
  line(times, values, x, y) {
    const { ctx } = this;
    ctx.beginPath();
    let drawing = false;
    for (let i = 0; i < times.length; i++) {
      const v = values[i];
      if (v === null) {
        drawing = false;
        continue;
      }
      if (drawing) ctx.lineTo(x(times[i]), y(v));
      else ctx.moveTo(x(times[i]), y(v));
      drawing = true;
    }
    ctx.stroke();
  }
}
