// The result viewer: result.glb (one morph-target-animated mesh per garment, vertex colours) in three.js,
// with play/pause, a frame slider, orbit controls and one visibility toggle per garment.

import {
  AnimationMixer, Box3, Color, DirectionalLight, HemisphereLight, LoopRepeat, PerspectiveCamera, Scene,
  Vector3, WebGLRenderer, GLTFLoader, OrbitControls,
} from './vendor/three.min.js';

export const BACKGROUND = 0xe9edf1;

export class Viewer {
  constructor(canvas) {
    this.canvas = canvas;
    // preserveDrawingBuffer: the browser test (and a person's "save image") reads the canvas back.
    this.renderer = new WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.scene = new Scene();
    this.scene.background = new Color(BACKGROUND);
    this.scene.add(new HemisphereLight(0xffffff, 0x8a8f96, 2.2));
    const sun = new DirectionalLight(0xffffff, 1.6);
    sun.position.set(1.5, 3, 2.5);
    this.scene.add(sun);
    this.camera = new PerspectiveCamera(35, 1, 0.01, 100);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.addEventListener('change', () => this.render());
    this.mixer = null;
    this.action = null;
    this.frames = 1;
    this.fps = 30;
    this.garments = [];
    this.playing = false;
    this.onFrame = () => {};
    this.last = 0;
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
  }

  resize() {
    const w = this.canvas.clientWidth || 640;
    const h = this.canvas.clientHeight || 460;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  async load(buffer) {
    const gltf = await new GLTFLoader().parseAsync(buffer, '');
    if (this.root) this.scene.remove(this.root);
    this.root = gltf.scene;
    this.scene.add(this.root);
    this.garments = [];
    this.root.traverse((o) => {
      if (o.isMesh) {
        // A node's extras name the garment (or mark the body); a multi-primitive mesh's parent holds them.
        const node = o.userData.garment_type || o.userData.body ? o : o.parent;
        if (!this.garments.some((g) => g.object === node)) {
          this.garments.push({ name: node.userData.name || node.name, object: node });
        }
        this.frames = Math.max(this.frames, node.userData.frames || 1);
      }
    });
    const clip = gltf.animations[0];
    if (clip) {
      this.mixer = new AnimationMixer(this.root);
      this.action = this.mixer.clipAction(clip);
      this.action.setLoop(LoopRepeat);
      this.action.play();
      // STEP keys at k / fps: the clip lasts (frames - 1) / fps.
      this.fps = this.frames > 1 && clip.duration > 0 ? (this.frames - 1) / clip.duration : 30;
    }
    this.frame(0);
    const box = new Box3().setFromObject(this.root);
    const centre = box.getCenter(new Vector3());
    const extent = box.getSize(new Vector3());
    const size = extent.length() || 1;
    // Far enough that the taller of the height and the width (over the aspect) fills 85% of the view.
    const half = Math.tan((this.camera.fov * Math.PI) / 360);
    const fill = Math.max(extent.y, extent.x / this.camera.aspect) / 0.85;
    const distance = fill / (2 * half) + extent.z / 2;
    this.controls.target.copy(centre);
    this.camera.position.set(centre.x, centre.y + 0.05 * fill, centre.z + distance);
    this.camera.near = size / 100;
    this.camera.far = size * 100;
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.render();
  }

  // Shows frame k (0-based) and stops there until played again.
  frame(k) {
    this.current = Math.max(0, Math.min(this.frames - 1, Math.round(k)));
    if (this.mixer && this.action) {
      // Half a frame in: STEP sampling is then never at a key's edge.
      this.action.time = (this.current + 0.5) / this.fps;
      this.mixer.update(0);
    }
    this.onFrame(this.current);
    this.render();
  }

  play() {
    if (this.playing) return;
    this.playing = true;
    this.last = performance.now();
    const tick = (now) => {
      if (!this.playing) return;
      if (now - this.last >= 1000 / this.fps) {
        this.last = now;
        this.frame((this.current + 1) % this.frames);
      }
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  pause() {
    this.playing = false;
  }

  toggle(index, visible) {
    const g = this.garments[index];
    if (g) g.object.visible = visible;
    this.render();
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }

  // Pixels unlike the background, and a coarse signature of the image: what the browser test compares.
  inspect() {
    this.render();
    const w = 96, h = 64;
    const c = document.createElement('canvas');
    c.width = w; c.height = h;
    const ctx = c.getContext('2d', { willReadFrequently: true });
    ctx.drawImage(this.canvas, 0, 0, w, h);
    const px = ctx.getImageData(0, 0, w, h).data;
    // The sRGB bytes the canvas shows for the background (a three.js Color would hold linear values).
    const [br, bgG, bb] = [16, 8, 0].map((shift) => (BACKGROUND >> shift) & 255);
    let foreground = 0;
    const signature = [];
    for (let i = 0; i < px.length; i += 4) {
      const d = Math.abs(px[i] - br) + Math.abs(px[i + 1] - bgG) + Math.abs(px[i + 2] - bb);
      if (d > 24) foreground += 1;
      signature.push(px[i], px[i + 1], px[i + 2]);
    }
    return { foreground: foreground / (w * h), signature };
  }
}
