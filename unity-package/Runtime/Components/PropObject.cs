// vrprops Unity helper: the prop's mesh, blendshapes, texture and material built from its folder
// through the C API, without a glTF importer.
using System;
using UnityEngine;
using UnityEngine.Rendering;

namespace VrProps.Unity
{
    /// <summary>
    /// Builds Unity objects from a prop's render mesh (<see cref="PropMesh"/>, read through the
    /// C API): the <see cref="Mesh"/> with one blendshape per prop weight (same names, one frame at
    /// weight 100), its texture and material, and a GameObject with a
    /// <see cref="SkinnedMeshRenderer"/> and a <see cref="TrackedProp"/>. The mesh is in Unity's
    /// axes (<see cref="CameraFrame.ToUnityPosition"/> of every position, normal and delta: a flip
    /// of y), so the component applies the converted rotation as is
    /// (<see cref="TrackedProp.meshImportedFromGltf"/> off). Main thread only (Unity objects).
    /// </summary>
    public static class PropObject
    {
        /// <summary>
        /// The mesh of <paramref name="m"/> in Unity's axes: positions, normals and deltas with y
        /// negated, triangles with their winding reversed (a mirror turns the outward side's
        /// counter-clockwise order into Unity's clockwise one), UVs with v flipped (Unity's v is up),
        /// 32-bit indices above 65,535 vertices, one blendshape frame per target at weight 100.
        /// </summary>
        public static Mesh BuildMesh(PropMesh m, string[] blendshapeNames, string name)
        {
            if (m == null)
            {
                throw new ArgumentNullException("m");
            }
            if (blendshapeNames == null || blendshapeNames.Length != m.MorphDeltas.Length)
            {
                throw new ArgumentException("one name per blendshape is needed", "blendshapeNames");
            }
            int n = m.VertexCount;
            var mesh = new Mesh();
            mesh.name = name;
            if (n > 65535)
            {
                mesh.indexFormat = IndexFormat.UInt32;
            }
            mesh.vertices = ToUnity(m.Positions);
            if (m.Normals != null)
            {
                mesh.normals = ToUnity(m.Normals);
            }
            if (m.Uvs != null)
            {
                var uv = new Vector2[n];
                for (int i = 0; i < n; i++)
                {
                    uv[i] = new Vector2(m.Uvs[2 * i], 1f - m.Uvs[2 * i + 1]);
                }
                mesh.uv = uv;
            }
            var tri = new int[m.Indices.Length];
            for (int t = 0; t + 2 < tri.Length; t += 3)
            {
                tri[t] = m.Indices[t];
                tri[t + 1] = m.Indices[t + 2];
                tri[t + 2] = m.Indices[t + 1];
            }
            mesh.triangles = tri;
            for (int k = 0; k < m.MorphDeltas.Length; k++)
            {
                mesh.AddBlendShapeFrame(blendshapeNames[k], 100f, ToUnity(m.MorphDeltas[k]), null, null);
            }
            if (m.Normals == null)
            {
                mesh.RecalculateNormals();
            }
            mesh.RecalculateBounds();
            return mesh;
        }

        /// <summary>
        /// The texture of <paramref name="m"/> (RGBA32, rows reordered bottom first as Unity stores
        /// them), or null when the prop has none (vertex colours are not carried by the C API).
        /// </summary>
        public static Texture2D BuildTexture(PropMesh m, string name)
        {
            if (m == null)
            {
                throw new ArgumentNullException("m");
            }
            if (m.Texture == null)
            {
                return null;
            }
            int w = m.TextureWidth, h = m.TextureHeight, row = 4 * w;
            var flipped = new byte[m.Texture.Length];
            for (int y = 0; y < h; y++)
            {
                Buffer.BlockCopy(m.Texture, (h - 1 - y) * row, flipped, y * row, row);
            }
            // No mip chain: LoadRawTextureData takes exactly the one level's bytes.
            var tex = new Texture2D(w, h, TextureFormat.RGBA32, false);
            tex.name = name;
            tex.LoadRawTextureData(flipped);
            tex.Apply();
            return tex;
        }

        /// <summary>
        /// A material of <paramref name="shader"/> (null: the render pipeline's default lit shader,
        /// "Universal Render Pipeline/Lit", "HDRP/Lit" or "Standard", the first found) with the texture.
        /// </summary>
        public static Material BuildMaterial(Texture2D texture, Shader shader, string name)
        {
            Shader s = shader ?? Shader.Find("Universal Render Pipeline/Lit") ?? Shader.Find("HDRP/Lit") ?? Shader.Find("Standard");
            if (s == null)
            {
                throw new InvalidOperationException("no lit shader found: pass one (the render pipeline's lit shader)");
            }
            var mat = new Material(s);
            mat.name = name;
            if (texture != null)
            {
                mat.mainTexture = texture;
            }
            return mat;
        }

        /// <summary>
        /// A GameObject named after the prop with a <see cref="SkinnedMeshRenderer"/> showing its
        /// mesh and texture and a <see cref="TrackedProp"/> pointing at <paramref name="propPath"/>,
        /// created inactive so that nothing starts before the caller has set the source: set the
        /// component's fields, then <c>SetActive(true)</c>.
        /// </summary>
        public static GameObject Create(VrProp prop, string propPath, Shader shader)
        {
            if (prop == null)
            {
                throw new ArgumentNullException("prop");
            }
            PropMesh m = PropMesh.Read(prop);
            string[] names = new string[prop.BlendshapeCount];
            prop.BlendshapeNames.CopyTo(names, 0);
            Mesh mesh = BuildMesh(m, names, prop.Name);
            Texture2D tex = BuildTexture(m, prop.Name);
            var go = new GameObject(prop.Name);
            go.SetActive(false);
            var smr = go.AddComponent<SkinnedMeshRenderer>();
            smr.sharedMesh = mesh;
            smr.sharedMaterial = BuildMaterial(tex, shader, prop.Name);
            var tracked = go.AddComponent<TrackedProp>();
            tracked.propPath = propPath;
            tracked.skinnedMeshRenderer = smr;
            tracked.meshImportedFromGltf = false;
            return go;
        }

        /// <summary>3 floats a vector in the tracker's axes to Unity vectors (y negated).</summary>
        static Vector3[] ToUnity(float[] xyz)
        {
            var v = new Vector3[xyz.Length / 3];
            for (int i = 0; i < v.Length; i++)
            {
                v[i] = new Vector3(xyz[3 * i], -xyz[3 * i + 1], xyz[3 * i + 2]);
            }
            return v;
        }
    }
}
