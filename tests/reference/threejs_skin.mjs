// Independent glTF skinning reference: three.js's CPU skinning, run in Node 20.
//
// Usage:
//   node tests/reference/threejs_skin.mjs INPUT.glb|INPUT.gltf ANIM_INDEX OUT.bin|OUT.json TIME...
//   node tests/reference/threejs_skin.mjs INPUT ANIM_INDEX OUT TIMES.json   (a JSON list of seconds)
//   --normalize-rotations (anywhere): scale every node's animated quaternion to unit length
//   before the world matrices are built (three itself does not; see below).
//
// Output, frames ordered like dwskin's positions.npy (skinned mesh nodes in node-index order,
// each node's primitives in order, each in its POSITION accessor's order):
//   OUT.bin       raw little-endian float32, shape (frames, vertices, 3), WORLD space;
//   OUT.bin.json  {"three": revision, "normalize_rotations": bool, "times": [...], "vertex_count": V,
//                  "primitives": [{"node", "mesh", "primitive", "vertex_offset", "vertex_count"}]}
//   OUT.json      the same object plus "positions": nested lists (frames, vertices, 3).
//
// What three (r187, read in its sources and checked on SimpleSkin by hand) does that matters:
// - Loading: GLTFLoader binds every skinned mesh with an IDENTITY bindMatrix
//   (`mesh.bind(skeleton, _identityMatrix)`), boneInverses = the skin's inverseBindMatrices.
//   SkinnedMesh.getVertexPosition(i) = bindMatrixInverse · Σ w_k · (bone_k.matrixWorld · IBM_k) · v,
//   and with AttachedBindMode bindMatrixInverse = inverse(mesh.matrixWorld) at the last
//   updateMatrixWorld. It is thus in the mesh's LOCAL space; this script multiplies by
//   mesh.matrixWorld, giving Σ w_k G_k IBM_k v: the glTF §3.7.3 world position, which ignores
//   the skinned mesh node's own transform.
// - Weights: GLTFLoader calls normalizeSkinWeights(): every vertex's four weights are divided
//   by their sum (L1) on load; all-zero weights become (1, 0, 0, 0).
// - Morph targets are applied before skinning (Mesh.getVertexPosition adds Σ weight · delta to
//   the base position, then SkinnedMesh applies the bone transforms).
// - Animation: LINEAR rotation is slerp along the shorter arc (Quaternion.slerpFlat flips the
//   sign when the dot product is negative); STEP holds the left key; CUBICSPLINE is the glTF
//   Hermite form with tangents scaled by the key interval, and GLTFCubicSplineQuaternionInterpolant
//   normalizes the quaternion result. Before the first / after the last key the end value is
//   held. Key times and values are float32; matrices are float64 (JS numbers).
// - LINEAR and STEP rotations are NOT normalized: a key held or hit exactly is used as stored,
//   a slerp of non-unit keys stays non-unit, and Matrix4.compose uses the quaternion as is,
//   giving |q|^2 R + (1 - |q|^2) I. SimpleSkin's keys (0, 0, 0.707, 0.707) have |q|^2 = 0.9997,
//   which moves its tip by about 4.7e-4 (2x 1e-4 of its bbox diagonal) against unit
//   quaternions. --normalize-rotations gives the unit-quaternion reading.
// - The action is played LoopOnce with clampWhenFinished, so t = clip duration gives the last
//   key (the default LoopRepeat would wrap to t = 0). Time is absolute: the clip is not shifted
//   to start at its first key.
// Textures and images are not loaded (no DOM in Node): parser.loadTexture resolves to null,
// which GLTFLoader's assignTexture accepts. Positions do not depend on them.

import { readFileSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

function usage(message) {
	process.stderr.write(`threejs_skin: ${message}\n` +
		'usage: node threejs_skin.mjs INPUT.glb|.gltf ANIM_INDEX OUT.bin|OUT.json TIME... | TIMES.json\n');
	process.exit(2);
}

function parseArgs(argv) {
	const normalizeRotations = argv.includes('--normalize-rotations');
	argv = argv.filter((a) => a !== '--normalize-rotations');
	if (argv.length < 4) usage('expected INPUT ANIM_INDEX OUT and at least one time');
	const [input, animText, out, ...rest] = argv;
	const animIndex = Number(animText);
	if (!Number.isInteger(animIndex) || animIndex < 0) usage(`ANIM_INDEX must be an integer >= 0, got ${animText}`);
	let times;
	if (rest.length === 1 && rest[0].endsWith('.json')) {
		times = JSON.parse(readFileSync(rest[0], 'utf8'));
	} else {
		times = rest.map(Number);
	}
	if (!Array.isArray(times) || times.length === 0 || !times.every(Number.isFinite)) {
		usage('times must be finite numbers (seconds)');
	}
	if (!out.endsWith('.bin') && !out.endsWith('.json')) usage('OUT must end in .bin or .json');
	return { input, animIndex, out, times, normalizeRotations };
}

// Buffers are read here rather than through three's FileLoader: Node's fetch cannot read
// relative file paths, and this keeps data: URIs and external .bin files on one path.
function bufferFromUri(uri, baseDir) {
	if (uri.startsWith('data:')) {
		const comma = uri.indexOf(',');
		const header = uri.slice(0, comma);
		const payload = uri.slice(comma + 1);
		const bytes = header.endsWith(';base64')
			? Buffer.from(payload, 'base64')
			: Buffer.from(decodeURIComponent(payload), 'latin1');
		return bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
	}
	const bytes = readFileSync(path.join(baseDir, decodeURIComponent(uri)));
	return bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
}

function nodePlugin(baseDir) {
	return (parser) => {
		const originalLoadBuffer = parser.loadBuffer.bind(parser);
		parser.loadBuffer = function (bufferIndex) {
			const def = parser.json.buffers[bufferIndex];
			if (def.uri === undefined) return originalLoadBuffer(bufferIndex); // GLB chunk
			return Promise.resolve(bufferFromUri(def.uri, baseDir));
		};
		parser.loadTexture = () => Promise.resolve(null);
		return { name: 'dwskin_node_io' };
	};
}

function loadGltf(input) {
	const bytes = readFileSync(input);
	const data = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
	const baseDir = path.dirname(path.resolve(input));
	const loader = new GLTFLoader();
	loader.register(nodePlugin(baseDir));
	return new Promise((resolve, reject) => {
		loader.parse(data, baseDir + path.sep, resolve, reject);
	});
}

// Each bound SkinnedMesh with its glTF node and primitive indices. A single-primitive mesh
// IS its node's object; a multi-primitive mesh is a Group (the node) of SkinnedMeshes.
function skinnedPrimitives(gltf) {
	const assoc = gltf.parser.associations;
	const found = [];
	gltf.scene.traverse((object) => {
		if (!object.isSkinnedMesh || !object.skeleton) return;
		const own = assoc.get(object) || {};
		let carrier = object;
		while (carrier && (assoc.get(carrier) || {}).nodes === undefined) carrier = carrier.parent;
		if (!carrier) throw new Error(`skinned mesh ${object.name} has no glTF node`);
		const nodeIndex = assoc.get(carrier).nodes;
		if (gltf.parser.json.nodes[nodeIndex].skin === undefined) return;
		found.push({ object, node: nodeIndex, mesh: own.meshes, primitive: own.primitives ?? 0 });
	});
	found.sort((a, b) => (a.node - b.node) || (a.primitive - b.primitive));
	return found;
}

function sample(gltf, animIndex, times, normalizeRotations) {
	const clips = gltf.animations;
	if (animIndex >= clips.length) {
		throw new Error(`animation ${animIndex} does not exist (the file has ${clips.length})`);
	}
	const scene = gltf.scene;
	const mixer = new THREE.AnimationMixer(scene);
	const action = mixer.clipAction(clips[animIndex]);
	action.setLoop(THREE.LoopOnce, 1);
	action.clampWhenFinished = true;
	action.play();

	const prims = skinnedPrimitives(gltf);
	let offset = 0;
	for (const p of prims) {
		p.vertex_offset = offset;
		p.vertex_count = p.object.geometry.attributes.position.count;
		offset += p.vertex_count;
	}
	const V = offset;
	const positions = new Float32Array(times.length * V * 3);
	const v = new THREE.Vector3();
	times.forEach((t, f) => {
		mixer.setTime(t);
		if (normalizeRotations) scene.traverse((o) => o.quaternion.normalize());
		scene.updateMatrixWorld(true);
		for (const p of prims) {
			p.object.skeleton.update();
			const world = p.object.matrixWorld;
			let k = (f * V + p.vertex_offset) * 3;
			for (let i = 0; i < p.vertex_count; i++) {
				p.object.getVertexPosition(i, v).applyMatrix4(world);
				positions[k++] = v.x;
				positions[k++] = v.y;
				positions[k++] = v.z;
			}
		}
	});
	const meta = {
		three: THREE.REVISION,
		normalize_rotations: normalizeRotations,
		times,
		vertex_count: V,
		primitives: prims.map(({ node, mesh, primitive, vertex_offset, vertex_count }) =>
			({ node, mesh, primitive, vertex_offset, vertex_count })),
	};
	return { meta, positions };
}

function write(out, meta, positions) {
	if (out.endsWith('.bin')) {
		writeFileSync(out, Buffer.from(positions.buffer, positions.byteOffset, positions.byteLength));
		writeFileSync(out + '.json', JSON.stringify(meta));
		return;
	}
	const V = meta.vertex_count;
	const frames = meta.times.map((_, f) => {
		const rows = [];
		for (let i = 0; i < V; i++) {
			const k = (f * V + i) * 3;
			rows.push([positions[k], positions[k + 1], positions[k + 2]]);
		}
		return rows;
	});
	writeFileSync(out, JSON.stringify({ ...meta, positions: frames }));
}

async function main() {
	const { input, animIndex, out, times, normalizeRotations } = parseArgs(process.argv.slice(2));
	let gltf;
	try {
		gltf = await loadGltf(input);
	} catch (err) {
		process.stderr.write(`threejs_skin: ${input}: GLTFLoader failed: ${err && err.message ? err.message : err}\n`);
		process.exit(1);
	}
	try {
		const { meta, positions } = sample(gltf, animIndex, times, normalizeRotations);
		write(out, meta, positions);
	} catch (err) {
		process.stderr.write(`threejs_skin: ${input}: ${err && err.message ? err.message : err}\n`);
		process.exit(1);
	}
}

main();
