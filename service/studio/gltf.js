// The studio's one glTF loader: three.js's GLTFLoader with the decoders of compressed
// GLBs (issue 23), all served from node_modules/three by studio_mount.py --
// MeshoptDecoder (EXT_meshopt_compression, with KHR_mesh_quantization) and DRACOLoader
// (KHR_draco_mesh_compression; its decoder runs in a Web Worker, so only in a page).

import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';
import { MeshoptDecoder } from 'three/addons/libs/meshopt_decoder.module.js';

/** Three's Draco decoder, relative to the studio page (/studio/vendor/...). */
export const DRACO_PATH = './vendor/three/examples/jsm/libs/draco/';

let draco = null;

/** A GLTFLoader that reads plain, meshopt- and (in a page) Draco-compressed GLBs. */
export function gltfLoader() {
  const loader = new GLTFLoader();
  loader.setMeshoptDecoder(MeshoptDecoder);
  if (typeof document !== 'undefined') {
    draco = draco || new DRACOLoader().setDecoderPath(new URL(DRACO_PATH, document.baseURI).href);
    loader.setDRACOLoader(draco);
  }
  return loader;
}
