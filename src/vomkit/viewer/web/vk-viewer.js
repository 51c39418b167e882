// The page's own widgets in `vomkit view`, a Vue plugin (window.vomkit_viewer):
//
// <vk-number>: a slider's number, typed into. Props: modelValue, min, max, step, unit.
// Enter or leaving the field commits a typed number when it is a number in [min, max]
// (a whole one for a step of 1); anything else is refused in the page: the field goes back
// to the current value and says why for a few seconds (class vk-number-refused).
// Emits "update:modelValue" with the number. The server checks the value again.
//
// <vk-curve-editor>: the opacity curve editor, the transfer function's opacity points drawn
// over a histogram of the volume's values (log counts), dragged with the mouse.
//
// Props: points ([[value, alpha], ...], the transfer function's own values), offset (the
// shifts added to every value when the curve is applied), histogram ({lo, hi, counts}).
// Drag a point to move it (between its neighbours' values, alpha in [0, 1]); double-click
// the background to add a point, double-click a point to remove it (two stay at least).
// Emits "update:points" while dragging (at most every 60 ms) and on release, "start" and
// "end" around a drag (the server renders at a reduced level of detail in between).
(function () {
  const W = 320, H = 150, PAD = 8;
  const THROTTLE_MS = 60;
  const editor = {
    props: {
      points: { type: Array, default: () => [] },
      offset: { type: Number, default: 0 },
      histogram: { type: Object, default: () => ({ lo: 0, hi: 1, counts: [] }) },
    },
    emits: ["update:points", "start", "end"],
    data() {
      return { local: null, drag: -1, frozen: null, last: 0, timer: null };
    },
    computed: {
      shown() { return this.local || this.points || []; },
      range() {
        if (this.frozen) return this.frozen;
        let lo = this.histogram.lo, hi = this.histogram.hi;
        for (const p of this.points || []) {
          lo = Math.min(lo, p[0] + this.offset);
          hi = Math.max(hi, p[0] + this.offset);
        }
        return hi > lo ? [lo, hi] : [lo, lo + 1];
      },
      bars() {
        const c = this.histogram.counts || [];
        const top = Math.log1p(Math.max(1, ...c));
        const [lo, hi] = this.range, n = c.length;
        const step = (this.histogram.hi - this.histogram.lo) / Math.max(n, 1);
        return c.map((v, i) => {
          const x0 = this.sx(this.histogram.lo + i * step), x1 = this.sx(this.histogram.lo + (i + 1) * step);
          const h = (H - 2 * PAD) * Math.log1p(v) / top;
          return { x: x0, w: Math.max(x1 - x0, 0.5), y: H - PAD - h, h };
        });
      },
      path() {
        const pts = this.shown;
        if (!pts.length) return "";
        const xy = pts.map((p) => `${this.sx(p[0] + this.offset).toFixed(1)},${this.sy(p[1]).toFixed(1)}`);
        return `M${PAD},${this.sy(pts[0][1]).toFixed(1)} L` + xy.join(" L") + ` L${W - PAD},${this.sy(pts[pts.length - 1][1]).toFixed(1)}`;
      },
      label() {
        const i = this.drag;
        if (i < 0 || !this.shown[i]) return `${this.range[0].toFixed(0)} .. ${this.range[1].toFixed(0)}`;
        const p = this.shown[i];
        return `value ${(p[0] + this.offset).toFixed(1)}, opacity ${p[1].toFixed(3)}`;
      },
    },
    methods: {
      sx(v) { const [lo, hi] = this.range; return PAD + (v - lo) / (hi - lo) * (W - 2 * PAD); },
      sy(a) { return H - PAD - a * (H - 2 * PAD); },
      at(ev) {
        const r = this.$refs.svg.getBoundingClientRect();
        const x = (ev.clientX - r.left) * W / r.width, y = (ev.clientY - r.top) * H / r.height;
        const [lo, hi] = this.range;
        const v = lo + (x - PAD) / (W - 2 * PAD) * (hi - lo) - this.offset;
        const a = Math.min(1, Math.max(0, (H - PAD - y) / (H - 2 * PAD)));
        return [v, a];
      },
      copy() { return (this.points || []).map((p) => [Number(p[0]), Number(p[1])]); },
      send(final) {
        const now = Date.now();
        clearTimeout(this.timer);
        if (final || now - this.last >= THROTTLE_MS) {
          this.last = now;
          this.$emit("update:points", this.local.map((p) => [p[0], p[1]]));
        } else {
          this.timer = setTimeout(() => this.send(true), THROTTLE_MS - (now - this.last));
        }
      },
      down(i, ev) {
        ev.preventDefault();
        this.frozen = this.range;
        this.local = this.copy();
        this.drag = i;
        this.$refs.svg.setPointerCapture(ev.pointerId);
        this.$emit("start");
      },
      move(ev) {
        if (this.drag < 0) return;
        const i = this.drag, pts = this.local;
        let [v, a] = this.at(ev);
        const left = i > 0 ? pts[i - 1][0] : -Infinity, right = i < pts.length - 1 ? pts[i + 1][0] : Infinity;
        v = Math.min(right, Math.max(left, Math.round(v * 100) / 100));
        pts[i] = [v, Math.round(a * 1000) / 1000];
        this.local = pts.slice();
        this.send(false);
      },
      up() {
        if (this.drag < 0) return;
        this.send(true);
        this.drag = -1;
        this.frozen = null;
        this.$emit("end");
        setTimeout(() => { if (this.drag < 0) this.local = null; }, 500);
      },
      add(ev) {
        const [v, a] = this.at(ev);
        const pts = this.copy();
        if (pts.length >= 64) return;
        let k = pts.findIndex((p) => p[0] > v);
        if (k < 0) k = pts.length;
        pts.splice(k, 0, [Math.round(v * 100) / 100, Math.round(a * 1000) / 1000]);
        this.$emit("update:points", pts);
      },
      remove(i) {
        const pts = this.copy();
        if (pts.length <= 2) return;
        pts.splice(i, 1);
        this.$emit("update:points", pts);
      },
    },
    template: `
      <div class="vk-curve">
        <svg ref="svg" :viewBox="'0 0 ${W} ${H}'" width="100%" class="vk-curve-svg"
             style="touch-action: none; user-select: none; background: rgba(128,128,128,0.08)"
             @pointermove="move" @pointerup="up" @pointercancel="up" @dblclick.self="add">
          <rect v-for="(b, i) in bars" :key="'b' + i" :x="b.x" :y="b.y" :width="b.w" :height="b.h"
                fill="rgba(128,128,128,0.45)" style="pointer-events: none" />
          <path :d="path" fill="none" stroke="#1976d2" stroke-width="1.5" style="pointer-events: none" />
          <circle v-for="(p, i) in shown" :key="'p' + i" :cx="sx(p[0] + offset)" :cy="sy(p[1])" r="5"
                  :class="'vk-curve-point vk-curve-point-' + i" fill="#fff" stroke="#1976d2"
                  stroke-width="2" style="cursor: grab" @pointerdown="down(i, $event)"
                  @dblclick.stop="remove(i)" />
        </svg>
        <div class="text-caption text-medium-emphasis vk-curve-label">{{ label }}</div>
      </div>`,
  };
  const number = {
    props: {
      modelValue: { type: Number, default: 0 },
      min: { type: Number, default: -Infinity },
      max: { type: Number, default: Infinity },
      step: { type: Number, default: 0 },
      unit: { type: String, default: "" },
    },
    emits: ["update:modelValue"],
    data() { return { text: null, refused: "", timer: null }; },
    computed: {
      decimals() {
        const s = this.step;
        return s > 0 && s < 1 ? Math.min(4, Math.ceil(-Math.log10(s) - 1e-9)) : 0;
      },
      shown() {
        if (this.text !== null) return this.text;
        const v = Number(this.modelValue);
        return Number.isFinite(v) ? v.toFixed(this.decimals) : String(this.modelValue);
      },
    },
    methods: {
      problem(text) {
        const t = String(text).trim();
        const v = Number(t);
        if (t === "" || !Number.isFinite(v)) return `not a number: ${t}`;
        if (v < this.min || v > this.max) return `${t} is not in [${this.min}, ${this.max}]`;
        if (this.step === 1 && !Number.isInteger(v)) return `${t} is not a whole number`;
        return "";
      },
      commit() {
        if (this.text === null) return;
        const text = this.text, bad = this.problem(text);
        this.text = null;
        clearTimeout(this.timer);
        if (bad) {
          this.refused = bad;
          this.timer = setTimeout(() => { this.refused = ""; }, 4000);
          return;
        }
        this.refused = "";
        const v = Number(String(text).trim());
        if (v !== this.modelValue) this.$emit("update:modelValue", v);
      },
      cancel() { this.text = null; },
    },
    template: `
      <span class="vk-number" :class="{ 'vk-number-refused': refused }" :title="refused">
        <input :value="shown" inputmode="decimal" size="7" class="vk-number-input"
               @input="text = $event.target.value" @keydown.enter="commit" @blur="commit"
               @keydown.esc="cancel"
               style="width: 64px; text-align: right; padding: 1px 4px; border-radius: 4px;
                      border: 1px solid rgba(128,128,128,0.5); font: inherit; color: inherit" />
        <span class="vk-number-unit text-caption ml-1" style="display: inline-block; min-width: 1.8em">{{ unit }}</span>
        <div v-if="refused" class="vk-number-error text-caption text-error">{{ refused }}</div>
      </span>`,
  };
  window.vomkit_viewer = {
    install(app) {
      app.component("vk-curve-editor", editor);
      app.component("vk-number", number);
    },
  };
})();
