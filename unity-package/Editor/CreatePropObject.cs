// vrprops editor: GameObject/VR Props/Create Prop Object builds a tracked prop's GameObject from its folder.
using System;
using System.IO;
using UnityEditor;
using UnityEngine;
using VrProps.Unity;

namespace VrProps.EditorTools
{
    /// <summary>
    /// The "Create Prop Object" menu item: asks for a prop folder (<c>NAME.vrprop</c>), builds its
    /// mesh with blendshapes, texture and material through the C API (<see cref="PropObject"/>; no
    /// glTF importer), saves them as assets under <c>Assets/VrProps/NAME/</c> so the scene keeps
    /// them, and adds a GameObject with a SkinnedMeshRenderer and a <see cref="TrackedProp"/>
    /// pointing at the folder (relative to StreamingAssets when it is there).
    /// </summary>
    public static class CreatePropObject
    {
        /// <summary>Where the assets go, below the project.</summary>
        public const string AssetRoot = "Assets/VrProps";

        [MenuItem("GameObject/VR Props/Create Prop Object", false, 10)]
        static void Menu()
        {
            string dir = EditorUtility.OpenFolderPanel("Prop folder (NAME.vrprop)", Application.streamingAssetsPath, "");
            if (string.IsNullOrEmpty(dir))
            {
                return;
            }
            try
            {
                GameObject go = Create(dir, AssetRoot);
                Undo.RegisterCreatedObjectUndo(go, "Create Prop Object");
                Selection.activeGameObject = go;
            }
            catch (Exception e)
            {
                EditorUtility.DisplayDialog("VR Props", "Cannot create the prop object: " + e.Message, "OK");
            }
        }

        /// <summary>
        /// Builds the prop of <paramref name="propDir"/> into a GameObject (active) and its mesh,
        /// texture and material into assets under <paramref name="assetRoot"/>/NAME/.
        /// </summary>
        /// <exception cref="VrPropsException">The prop does not load.</exception>
        public static GameObject Create(string propDir, string assetRoot)
        {
            using (VrProp prop = VrProp.Load(propDir))
            {
                GameObject go = PropObject.Create(prop, PropPath(propDir), null);
                var smr = go.GetComponent<SkinnedMeshRenderer>();
                string folder = assetRoot + "/" + prop.Name;
                Directory.CreateDirectory(folder);
                AssetDatabase.CreateAsset(smr.sharedMesh, folder + "/" + prop.Name + "-mesh.asset");
                if (smr.sharedMaterial.mainTexture != null)
                {
                    AssetDatabase.CreateAsset(smr.sharedMaterial.mainTexture, folder + "/" + prop.Name + "-texture.asset");
                }
                AssetDatabase.CreateAsset(smr.sharedMaterial, folder + "/" + prop.Name + ".mat");
                AssetDatabase.SaveAssets();
                go.SetActive(true);
                return go;
            }
        }

        /// <summary>
        /// A prefab of the prop of <paramref name="propDir"/> at
        /// <paramref name="assetRoot"/>/NAME/NAME.prefab (the object of <see cref="Create"/>, its
        /// assets beside it; the scene object is removed again). The Build Prop window makes one
        /// after every build. Returns the prefab's asset path.
        /// </summary>
        public static string CreatePrefab(string propDir, string assetRoot)
        {
            GameObject go = Create(propDir, assetRoot);
            try
            {
                string path = assetRoot + "/" + go.name + "/" + go.name + ".prefab";
                PrefabUtility.SaveAsPrefabAsset(go, path);
                return path;
            }
            finally
            {
                UnityEngine.Object.DestroyImmediate(go);
            }
        }

        /// <summary>The folder as the component takes it: relative to StreamingAssets when inside it.</summary>
        public static string PropPath(string propDir)
        {
            string full = Path.GetFullPath(propDir).TrimEnd('/', '\\');
            string streaming = Path.GetFullPath(Application.streamingAssetsPath).TrimEnd('/', '\\');
            if (full.StartsWith(streaming + Path.DirectorySeparatorChar, StringComparison.Ordinal))
            {
                return full.Substring(streaming.Length + 1);
            }
            return full;
        }
    }
}
