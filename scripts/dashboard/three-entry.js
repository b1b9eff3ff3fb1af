// The parts of three.js the dashboard's viewer uses, bundled and minified by scripts/dashboard/vendor.sh
// into templates/dashboard/vendor/three.min.js (three from package.json, pinned).
export {
  AnimationMixer,
  Box3,
  Color,
  DirectionalLight,
  HemisphereLight,
  LoopRepeat,
  PerspectiveCamera,
  Scene,
  Vector3,
  WebGLRenderer,
} from 'three';
export { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
export { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
