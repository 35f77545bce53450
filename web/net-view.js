// The net in 3-D at one deployment angle: elements coloured by tension (one scale for the
// whole job, so colours compare between angles), slack ones grey and dashed, the truss's
// rods dark. WebGL through three.js where the browser has it, else the same drawing on a
// 2-D canvas. Drag or the arrow keys turn it, the wheel or +/- zoom.

const BACKGROUND = "#ffffff";
const SLACK = "#9a9a9a";
const TRUSS = "#333333";
// A perceptually ordered ramp (viridis' stops): low tension dark blue, high yellow.
const RAMP = ["#440154", "#3b528b", "#21918c", "#5ec962", "#fde725"];

/** The ramp's colour at `f` in [0, 1], as [r, g, b] in [0, 1]. */
export function rampColor(f) {
  const x = Math.min(1, Math.max(0, Number.isFinite(f) ? f : 0)) * (RAMP.length - 1);
  const i = Math.min(RAMP.length - 2, Math.floor(x));
  const a = hex(RAMP[i]);
  const b = hex(RAMP[i + 1]);
  const t = x - i;
  return a.map((v, k) => v + (b[k] - v) * t);
}
const hex = (h) => [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16) / 255);
const css = ([r, g, b]) => `rgb(${Math.round(r * 255)}, ${Math.round(g * 255)}, ${Math.round(b * 255)})`;

export const RAMP_CSS = `linear-gradient(to right, ${RAMP.join(", ")})`;

function webglAvailable() {
  try {
    const probe = document.createElement("canvas");
    // three.js draws with WebGL 2 only.
    const gl = probe.getContext("webgl2");
    gl?.getExtension("WEBGL_lose_context")?.loseContext();
    return Boolean(gl);
  } catch {
    return false;
  }
}

/** The segments of a state: [ax, ay, az, bx, by, bz] per taut element, slack element and
 * truss member, with each taut element's tension. */
function segments(state) {
  const at = new Map(state.nodes.map((n) => [n.id, [n.x, n.y, n.z]]));
  const taut = [];
  const tensions = [];
  const slack = [];
  for (const e of state.elements) {
    const seg = [...at.get(e.nodes[0]), ...at.get(e.nodes[1])];
    if (e.taut && e.tension > 0) {
      taut.push(seg);
      tensions.push(e.tension);
    } else slack.push(seg);
  }
  const joints = state.truss.joints.map((j) => [j.x, j.y, j.z]);
  const members = state.truss.members.map((m) => [...joints[m.joints[0]], ...joints[m.joints[1]]]);
  return { taut, tensions, slack, members };
}

/** The middle and the radius of everything drawn [m]. */
function bounds(segs) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (const s of [...segs.taut, ...segs.slack, ...segs.members]) {
    for (let k = 0; k < 6; k++) {
      lo[k % 3] = Math.min(lo[k % 3], s[k]);
      hi[k % 3] = Math.max(hi[k % 3], s[k]);
    }
  }
  const mid = lo.map((v, k) => (v + hi[k]) / 2);
  const radius = Math.max(1e-6, Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2);
  return { mid, radius };
}

/** The view's screen axes for yaw and pitch [rad]: y (the battens' direction) is up. */
function basis(yaw, pitch) {
  const dir = [Math.cos(pitch) * Math.sin(yaw), Math.sin(pitch), Math.cos(pitch) * Math.cos(yaw)];
  const right = [Math.cos(yaw), 0, -Math.sin(yaw)];
  const up = [
    dir[1] * right[2] - dir[2] * right[1],
    dir[2] * right[0] - dir[0] * right[2],
    dir[0] * right[1] - dir[1] * right[0],
  ];
  return { dir, right, up };
}

/**
 * A net view in `container`: `show(state, peak)` draws a state of `GET /v1/jobs/{id}/net`
 * with tensions coloured on [0, peak] N. `info` says which renderer draws and what it drew.
 */
export function createNetView(container) {
  const canvas = document.createElement("canvas");
  canvas.tabIndex = 0;
  canvas.setAttribute("role", "img");
  canvas.setAttribute("aria-label", "The cable net and the truss in 3-D; arrow keys turn it, + and - zoom");
  container.append(canvas);
  const view = { yaw: 0.6, pitch: 0.6, zoom: 1 };
  // What the view shows, for a look from outside: its renderer, counts and orientation.
  const info = { renderer: null, drawn: null, view };
  let current = null;
  let three = null;
  let ctx2d = null;

  const size = () => {
    const width = Math.max(240, container.clientWidth || 600);
    return { width, height: Math.round(Math.min(520, Math.max(240, width * 0.6))) };
  };

  let destroyed = false;
  const draw = () => {
    if (!current || destroyed) return;
    const { width, height } = size();
    lastWidth = width;
    if (three) drawWebgl(three, current, view, width, height);
    else drawCanvas(ctx2d, canvas, current, view, width, height);
  };

  const ready = (async () => {
    if (webglAvailable()) {
      try {
        const THREE = await import("/ui/vendor/three.module.min.js");
        const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
        renderer.setPixelRatio(window.devicePixelRatio || 1);
        renderer.setClearColor(BACKGROUND);
        three = { THREE, renderer, scene: new THREE.Scene(), objects: [] };
        info.renderer = "webgl";
        return;
      } catch {
        three = null;
      }
    }
    ctx2d = canvas.getContext("2d");
    info.renderer = "canvas";
  })();

  // Turning and zooming: a drag, the arrow keys, the wheel, + and -.
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    turn((e.clientX - drag.x) * 0.01, (e.clientY - drag.y) * 0.01);
    drag = { x: e.clientX, y: e.clientY };
  });
  canvas.addEventListener("pointerup", () => (drag = null));
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    zoomBy(e.deltaY < 0 ? 1.1 : 1 / 1.1);
  });
  canvas.addEventListener("keydown", (e) => {
    const keys = { ArrowLeft: [-0.1, 0], ArrowRight: [0.1, 0], ArrowUp: [0, -0.1], ArrowDown: [0, 0.1] };
    if (keys[e.key]) turn(...keys[e.key]);
    else if (e.key === "+" || e.key === "=") zoomBy(1.2);
    else if (e.key === "-") zoomBy(1 / 1.2);
    else return;
    e.preventDefault();
  });
  const turn = (dyaw, dpitch) => {
    view.yaw -= dyaw;
    view.pitch = Math.min(1.5, Math.max(-1.5, view.pitch + dpitch));
    draw();
  };
  const zoomBy = (f) => {
    view.zoom = Math.min(20, Math.max(0.2, view.zoom * f));
    draw();
  };
  // Drawn again in the next frame, not in the observer's callback (whose size change it
  // would observe again).
  let lastWidth = 0;
  const resize = new ResizeObserver(() =>
    requestAnimationFrame(() => {
      // Small changes (a scroll bar coming and going) would resize it back and forth.
      if (Math.abs(size().width - lastWidth) > 16) draw();
    }),
  );
  resize.observe(container);

  return {
    info,
    canvas,
    async show(state, peak) {
      await ready;
      const segs = segments(state);
      current = { segs, peak: peak > 0 ? peak : Math.max(0, ...segs.tensions), ...bounds(segs) };
      draw();
      info.drawn = { taut: segs.taut.length, slack: segs.slack.length, members: segs.members.length, phi_deg: state.phi_deg };
    },
    destroy() {
      destroyed = true;
      resize.disconnect();
      if (three) {
        for (const o of three.objects) {
          o.geometry.dispose();
          o.material.dispose();
        }
        three.renderer.dispose();
        three.renderer.forceContextLoss();
      }
    },
  };
}

function drawCanvas(ctx, canvas, cur, view, width, height) {
  const ratio = window.devicePixelRatio || 1;
  canvas.width = Math.round(width * ratio);
  canvas.height = Math.round(height * ratio);
  canvas.style.width = `${width}px`;
  canvas.style.height = `${height}px`;
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.fillStyle = BACKGROUND;
  ctx.fillRect(0, 0, width, height);
  const { right, up } = basis(view.yaw, view.pitch);
  // The bounding sphere's radius to 0.6 of the shorter side: the drawing nearly fills it.
  const scale = (view.zoom * 0.6 * Math.min(width, height)) / cur.radius;
  const project = (s, o) => {
    const v = [s[o] - cur.mid[0], s[o + 1] - cur.mid[1], s[o + 2] - cur.mid[2]];
    return [
      width / 2 + scale * (v[0] * right[0] + v[1] * right[1] + v[2] * right[2]),
      height / 2 - scale * (v[0] * up[0] + v[1] * up[1] + v[2] * up[2]),
    ];
  };
  const line = (s) => {
    const [ax, ay] = project(s, 0);
    const [bx, by] = project(s, 3);
    ctx.beginPath();
    ctx.moveTo(ax, ay);
    ctx.lineTo(bx, by);
    ctx.stroke();
  };
  ctx.lineWidth = 2;
  ctx.strokeStyle = TRUSS;
  cur.segs.members.forEach(line);
  ctx.lineWidth = 1;
  ctx.setLineDash([4, 3]);
  ctx.strokeStyle = SLACK;
  cur.segs.slack.forEach(line);
  ctx.setLineDash([]);
  cur.segs.taut.forEach((s, i) => {
    ctx.strokeStyle = css(rampColor(cur.segs.tensions[i] / cur.peak));
    line(s);
  });
}

function drawWebgl(three, cur, view, width, height) {
  const { THREE, renderer, scene } = three;
  renderer.setSize(width, height);
  for (const o of three.objects) {
    scene.remove(o);
    o.geometry.dispose();
    o.material.dispose();
  }
  three.objects = [];
  const geometry = (segs) => {
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.Float32BufferAttribute(segs.flat(), 3));
    return g;
  };
  const add = (o) => {
    scene.add(o);
    three.objects.push(o);
    return o;
  };
  if (cur.segs.members.length) add(new THREE.LineSegments(geometry(cur.segs.members), new THREE.LineBasicMaterial({ color: TRUSS })));
  if (cur.segs.slack.length) {
    const dash = cur.radius / 60;
    add(new THREE.LineSegments(geometry(cur.segs.slack), new THREE.LineDashedMaterial({ color: SLACK, dashSize: dash, gapSize: dash }))).computeLineDistances();
  }
  if (cur.segs.taut.length) {
    const g = geometry(cur.segs.taut);
    // The ramp's colours are sRGB; three.js takes vertex colours in its linear working
    // space, so each is converted as the legend's CSS colour would be.
    const colour = new THREE.Color();
    const colors = cur.segs.tensions.flatMap((t) => {
      const [r, g, b] = rampColor(t / cur.peak);
      colour.setRGB(r, g, b, THREE.SRGBColorSpace);
      return [colour.r, colour.g, colour.b, colour.r, colour.g, colour.b];
    });
    g.setAttribute("color", new THREE.Float32BufferAttribute(colors, 3));
    add(new THREE.LineSegments(g, new THREE.LineBasicMaterial({ vertexColors: true })));
  }
  const half = cur.radius / (view.zoom * 1.2);
  const aspect = width / height;
  const fit = aspect >= 1 ? [half * aspect, half] : [half, half / aspect];
  const camera = new THREE.OrthographicCamera(-fit[0], fit[0], fit[1], -fit[1], 0.01 * cur.radius, 20 * cur.radius);
  const { dir } = basis(view.yaw, view.pitch);
  camera.position.set(cur.mid[0] + 5 * cur.radius * dir[0], cur.mid[1] + 5 * cur.radius * dir[1], cur.mid[2] + 5 * cur.radius * dir[2]);
  camera.up.set(0, 1, 0);
  camera.lookAt(cur.mid[0], cur.mid[1], cur.mid[2]);
  renderer.render(scene, camera);
}
