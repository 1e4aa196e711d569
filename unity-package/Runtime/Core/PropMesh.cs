// vrprops C# layer: a prop's render mesh read through the C API. No UnityEngine dependency.
using System;
using VrProps.Native;

namespace VrProps
{
    /// <summary>
    /// A prop's render mesh as model.glb holds it, read through the C API (no glTF importer
    /// needed): per render vertex positions (metres, the pose's object frame, OpenCV-style
    /// right-handed axes), normals and UVs (glTF's v-down) when present, triangles, one delta array
    /// per blendshape (<see cref="VrProp.BlendshapeNames"/> order) and the RGBA8 texture. A
    /// Unity mesh takes <see cref="CameraFrame.ToUnityPosition"/> of each position and the
    /// triangles with their winding flipped. Immutable; any thread.
    /// </summary>
    public sealed class PropMesh
    {
        /// <summary>3 floats a vertex, metres.</summary>
        public float[] Positions { get; private set; }
        /// <summary>3 floats a vertex, or null.</summary>
        public float[] Normals { get; private set; }
        /// <summary>2 floats a vertex (v down), or null.</summary>
        public float[] Uvs { get; private set; }
        /// <summary>3 indices a triangle, counter-clockwise seen from outside.</summary>
        public int[] Indices { get; private set; }
        /// <summary>Per blendshape, 3 floats a vertex, metres.</summary>
        public float[][] MorphDeltas { get; private set; }
        /// <summary>RGBA8 rows, top first, or null.</summary>
        public byte[] Texture { get; private set; }
        /// <summary>Texture size, pixels (0 without one).</summary>
        public int TextureWidth { get; private set; }
        /// <summary>See <see cref="TextureWidth"/>.</summary>
        public int TextureHeight { get; private set; }

        /// <summary>Render vertices.</summary>
        public int VertexCount
        {
            get { return Positions.Length / 3; }
        }

        /// <summary>Reads the mesh of a loaded prop.</summary>
        /// <exception cref="VrPropsException">A library problem.</exception>
        public static unsafe PropMesh Read(VrProp prop)
        {
            if (prop == null)
            {
                throw new ArgumentNullException("prop");
            }
            VrpProp* p = (VrpProp*)prop.Handle.DangerousGetHandle();
            VrpMeshCounts c;
            Interop.Check(NativeMethods.vrp_prop_mesh_counts(p, &c), "reading the mesh's sizes");
            int v = checked((int)c.vertices), t = checked((int)c.triangles);
            var m = new PropMesh
            {
                Positions = new float[3 * v],
                Normals = c.has_normals != 0 ? new float[3 * v] : null,
                Uvs = c.has_uvs != 0 ? new float[2 * v] : null,
                Indices = new int[3 * t],
                MorphDeltas = new float[checked((int)c.morph_targets)][],
            };
            var idx = new uint[3 * t];
            fixed (float* pos = m.Positions)
            fixed (float* nrm = m.Normals)
            fixed (float* uv = m.Uvs)
            fixed (uint* ip = idx)
            {
                Interop.Check(NativeMethods.vrp_prop_mesh_copy(p, pos, nrm, uv, ip, (UIntPtr)v, (UIntPtr)t), "copying the mesh");
            }
            for (int i = 0; i < idx.Length; i++)
            {
                m.Indices[i] = checked((int)idx[i]);
            }
            for (int k = 0; k < m.MorphDeltas.Length; k++)
            {
                var d = new float[3 * v];
                fixed (float* dp = d)
                {
                    Interop.Check(NativeMethods.vrp_prop_morph_target_copy(p, (uint)k, dp, (UIntPtr)v), "copying blendshape " + k);
                }
                m.MorphDeltas[k] = d;
            }
            if (c.texture_width > 0 && c.texture_height > 0)
            {
                m.TextureWidth = checked((int)c.texture_width);
                m.TextureHeight = checked((int)c.texture_height);
                m.Texture = new byte[checked(4 * m.TextureWidth * m.TextureHeight)];
                fixed (byte* tp = m.Texture)
                {
                    Interop.Check(NativeMethods.vrp_prop_texture_copy(p, tp, (UIntPtr)m.Texture.Length), "copying the texture");
                }
            }
            return m;
        }

        /// <summary>
        /// The deformed positions at blend weights <paramref name="weights"/> (one per blendshape,
        /// as the tracker reports them): <c>Positions + sum_k weights[k] * MorphDeltas[k]</c>, into
        /// <paramref name="output"/> (3 floats a vertex).
        /// </summary>
        public void Deform(float[] weights, float[] output)
        {
            if (weights == null || output == null)
            {
                throw new ArgumentNullException(weights == null ? "weights" : "output");
            }
            if (weights.Length != MorphDeltas.Length || output.Length != Positions.Length)
            {
                throw new ArgumentException("one weight per blendshape and 3 floats a vertex are needed");
            }
            Array.Copy(Positions, output, Positions.Length);
            for (int k = 0; k < weights.Length; k++)
            {
                float w = weights[k];
                if (w == 0f)
                {
                    continue;
                }
                float[] d = MorphDeltas[k];
                for (int i = 0; i < output.Length; i++)
                {
                    output[i] += w * d[i];
                }
            }
        }
    }
}
