// Small stand-ins for the UnityEngine / UnityEditor API that the package's Unity-facing scripts
// use, so that Mono's mcs can compile them and tests can drive the component's update logic.
// No Unity reference assemblies are reachable from this machine: these stubs prove our code
// against the API surface as we use it, not Unity's own behaviour. Math that the tests check
// (quaternion product, Transform.TransformPoint) is implemented for real; the rest is inert.
using System;
using System.Collections.Generic;

namespace UnityEngine
{
    public class Object
    {
        public string name = "";
        public static readonly List<Object> Destroyed = new List<Object>();

        public static void DestroyImmediate(Object obj)
        {
            Destroyed.Add(obj);
        }
    }

    public class Component : Object
    {
        public GameObject gameObject;

        public Transform transform
        {
            get { return gameObject.transform; }
        }

        public T GetComponentInChildren<T>() where T : Component
        {
            return gameObject.FindInChildren<T>();
        }

        public T GetComponent<T>() where T : Component
        {
            return gameObject.GetComponent<T>();
        }
    }

    public class Behaviour : Component
    {
        public bool enabled = true;
    }

    public class MonoBehaviour : Behaviour
    {
    }

    public class Renderer : Component
    {
        public bool enabled = true;
    }

    public sealed class GameObject : Object
    {
        public readonly Transform transform;
        readonly List<Component> components = new List<Component>();

        public GameObject(string name)
        {
            this.name = name;
            transform = new Transform(this);
            components.Add(transform);
        }

        public GameObject() : this("GameObject")
        {
        }

        bool active = true;

        public bool activeSelf
        {
            get { return active; }
        }

        public void SetActive(bool value)
        {
            active = value;
        }

        public T AddComponent<T>() where T : Component, new()
        {
            var c = new T();
            c.gameObject = this;
            components.Add(c);
            return c;
        }

        public T GetComponent<T>() where T : Component
        {
            foreach (Component c in components)
            {
                if (c is T)
                {
                    return (T)c;
                }
            }
            return null;
        }

        internal T FindInChildren<T>() where T : Component
        {
            T mine = GetComponent<T>();
            if (mine != null)
            {
                return mine;
            }
            foreach (Transform child in transform.children)
            {
                T found = child.gameObject.FindInChildren<T>();
                if (found != null)
                {
                    return found;
                }
            }
            return null;
        }
    }

    public sealed class Transform : Component
    {
        internal readonly List<Transform> children = new List<Transform>();
        Transform parentTransform;
        public Vector3 position;
        public Quaternion rotation = Quaternion.identity;

        internal Transform(GameObject owner)
        {
            gameObject = owner;
        }

        public Transform parent
        {
            get { return parentTransform; }
            set
            {
                if (parentTransform != null)
                {
                    parentTransform.children.Remove(this);
                }
                parentTransform = value;
                if (value != null)
                {
                    value.children.Add(this);
                }
            }
        }

        public void SetParent(Transform p, bool worldPositionStays)
        {
            SetParent(p);
        }

        public void SetParent(Transform p)
        {
            parent = p;
        }

        /// <summary>World position of a local point (unit scale).</summary>
        public Vector3 TransformPoint(Vector3 local)
        {
            return rotation * local + position;
        }
    }

    public struct Vector3
    {
        public float x, y, z;

        public Vector3(float x, float y, float z)
        {
            this.x = x;
            this.y = y;
            this.z = z;
        }

        public static Vector3 zero
        {
            get { return new Vector3(0f, 0f, 0f); }
        }

        public static Vector3 operator +(Vector3 a, Vector3 b)
        {
            return new Vector3(a.x + b.x, a.y + b.y, a.z + b.z);
        }

        public static Vector3 operator -(Vector3 a, Vector3 b)
        {
            return new Vector3(a.x - b.x, a.y - b.y, a.z - b.z);
        }

        public static Vector3 operator *(Vector3 a, float s)
        {
            return new Vector3(a.x * s, a.y * s, a.z * s);
        }

        public static Vector3 Lerp(Vector3 a, Vector3 b, float t)
        {
            t = Mathf.Clamp01(t);
            return a + (b - a) * t;
        }

        public float magnitude
        {
            get { return (float)Math.Sqrt(x * x + y * y + z * z); }
        }

        public override string ToString()
        {
            return "(" + x + ", " + y + ", " + z + ")";
        }
    }

    public struct Quaternion
    {
        public float x, y, z, w;

        public Quaternion(float x, float y, float z, float w)
        {
            this.x = x;
            this.y = y;
            this.z = z;
            this.w = w;
        }

        public static Quaternion identity
        {
            get { return new Quaternion(0f, 0f, 0f, 1f); }
        }

        public static Quaternion operator *(Quaternion a, Quaternion b)
        {
            return new Quaternion(
                a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
                a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
                a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
                a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z);
        }

        public static Vector3 operator *(Quaternion q, Vector3 v)
        {
            float tx = 2f * (q.y * v.z - q.z * v.y);
            float ty = 2f * (q.z * v.x - q.x * v.z);
            float tz = 2f * (q.x * v.y - q.y * v.x);
            return new Vector3(
                v.x + q.w * tx + (q.y * tz - q.z * ty),
                v.y + q.w * ty + (q.z * tx - q.x * tz),
                v.z + q.w * tz + (q.x * ty - q.y * tx));
        }

        /// <summary>Normalised linear interpolation on the shorter arc (enough for the tests).</summary>
        public static Quaternion Slerp(Quaternion a, Quaternion b, float t)
        {
            t = Mathf.Clamp01(t);
            float d = a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w;
            float s = d < 0f ? -1f : 1f;
            var q = new Quaternion(a.x + t * (s * b.x - a.x), a.y + t * (s * b.y - a.y), a.z + t * (s * b.z - a.z), a.w + t * (s * b.w - a.w));
            float n = (float)Math.Sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w);
            return new Quaternion(q.x / n, q.y / n, q.z / n, q.w / n);
        }

        public override string ToString()
        {
            return "(" + x + ", " + y + ", " + z + ", " + w + ")";
        }
    }

    public static class Mathf
    {
        public static float Pow(float f, float p)
        {
            return (float)Math.Pow(f, p);
        }

        public static float Clamp01(float v)
        {
            return v < 0f ? 0f : (v > 1f ? 1f : v);
        }
    }

    public static class Time
    {
        public static float deltaTime = 1f / 60f;
    }

    public static class Application
    {
        public static string streamingAssetsPath = "/nonexistent/StreamingAssets";
        public static string dataPath = "/nonexistent/Assets";
    }

    public static class Debug
    {
        public static readonly List<string> Logged = new List<string>();

        public static void Log(object message)
        {
            Logged.Add("log: " + message);
        }

        public static void LogWarning(object message, Object context)
        {
            Logged.Add("warning: " + message);
        }

        public static void LogError(object message, Object context)
        {
            Logged.Add("error: " + message);
        }

        public static void LogError(object message)
        {
            Logged.Add("error: " + message);
        }
    }

    public sealed class Mesh : Object
    {
        public readonly List<string> blendShapeNames = new List<string>();
        public readonly List<Vector3[]> blendShapeDeltas = new List<Vector3[]>();
        public UnityEngine.Rendering.IndexFormat indexFormat = UnityEngine.Rendering.IndexFormat.UInt16;
        public Vector3[] vertices = new Vector3[0];
        public Vector3[] normals = new Vector3[0];
        public Vector2[] uv = new Vector2[0];
        public int[] triangles = new int[0];
        public int boundsRecalculated;
        public int normalsRecalculated;

        public int vertexCount
        {
            get { return vertices.Length; }
        }

        public void AddBlendShapeFrame(string shapeName, float frameWeight, Vector3[] deltaVertices, Vector3[] deltaNormals, Vector3[] deltaTangents)
        {
            if (deltaVertices == null || deltaVertices.Length != vertices.Length)
            {
                throw new ArgumentException("one delta per vertex");
            }
            blendShapeNames.Add(shapeName);
            blendShapeDeltas.Add(deltaVertices);
        }

        public void GetBlendShapeFrameVertices(int shapeIndex, int frameIndex, Vector3[] deltaVertices, Vector3[] deltaNormals, Vector3[] deltaTangents)
        {
            Array.Copy(blendShapeDeltas[shapeIndex], deltaVertices, deltaVertices.Length);
        }

        public void RecalculateBounds()
        {
            boundsRecalculated++;
        }

        public void RecalculateNormals()
        {
            normalsRecalculated++;
        }

        public int blendShapeCount
        {
            get { return blendShapeNames.Count; }
        }

        public int GetBlendShapeIndex(string blendShapeName)
        {
            return blendShapeNames.IndexOf(blendShapeName);
        }

        public string GetBlendShapeName(int shapeIndex)
        {
            return blendShapeNames[shapeIndex];
        }
    }

    public enum TextureFormat
    {
        RGBA32 = 4,
    }

    public class Texture : Object
    {
    }

    public sealed class Texture2D : Texture
    {
        public readonly int width, height;
        public readonly TextureFormat format;
        byte[] raw = new byte[0];
        public int applied;

        public Texture2D(int width, int height, TextureFormat textureFormat, bool mipChain)
        {
            this.width = width;
            this.height = height;
            format = textureFormat;
        }

        public void LoadRawTextureData(byte[] data)
        {
            if (data == null || data.Length != 4 * width * height)
            {
                throw new ArgumentException("RGBA32 needs 4 bytes a pixel");
            }
            raw = (byte[])data.Clone();
        }

        public byte[] GetRawTextureData()
        {
            return (byte[])raw.Clone();
        }

        public void Apply()
        {
            applied++;
        }
    }

    public sealed class Shader : Object
    {
        public static Shader Find(string name)
        {
            return name == "Standard" ? new Shader { name = name } : null;
        }
    }

    public sealed class Material : Object
    {
        public readonly Shader shader;
        public Texture mainTexture;

        public Material(Shader shader)
        {
            this.shader = shader;
        }
    }

    public sealed class SkinnedMeshRenderer : Renderer
    {
        public Mesh sharedMesh;
        public Material sharedMaterial;
        public readonly Dictionary<int, float> weights = new Dictionary<int, float>();

        public void SetBlendShapeWeight(int index, float value)
        {
            if (sharedMesh == null || index < 0 || index >= sharedMesh.blendShapeCount)
            {
                throw new IndexOutOfRangeException("blendshape index " + index);
            }
            weights[index] = value;
        }

        public float GetBlendShapeWeight(int index)
        {
            float v;
            return weights.TryGetValue(index, out v) ? v : 0f;
        }
    }

    public sealed class Camera : Behaviour
    {
        public static Camera main;
    }

    [AttributeUsage(AttributeTargets.Field)]
    public sealed class TooltipAttribute : Attribute
    {
        public TooltipAttribute(string tooltip)
        {
        }
    }

    [AttributeUsage(AttributeTargets.Field)]
    public sealed class RangeAttribute : Attribute
    {
        public RangeAttribute(float min, float max)
        {
        }
    }

    [AttributeUsage(AttributeTargets.Field)]
    public sealed class HeaderAttribute : Attribute
    {
        public HeaderAttribute(string header)
        {
        }
    }

    [AttributeUsage(AttributeTargets.Class)]
    public sealed class CreateAssetMenuAttribute : Attribute
    {
        public string fileName = "";
        public string menuName = "";
    }

    [AttributeUsage(AttributeTargets.Class)]
    public sealed class AddComponentMenu : Attribute
    {
        public AddComponentMenu(string menuName)
        {
        }
    }

    public class ScriptableObject : Object
    {
        public static T CreateInstance<T>() where T : ScriptableObject, new()
        {
            return new T();
        }

    }

    public struct Vector2
    {
        public float x, y;

        public Vector2(float x, float y)
        {
            this.x = x;
            this.y = y;
        }
    }

    public struct Rect
    {
        public float x, y, width, height;

        public Rect(float x, float y, float width, float height)
        {
            this.x = x;
            this.y = y;
            this.width = width;
            this.height = height;
        }
    }

    public sealed class GUIContent
    {
        public string text;

        public GUIContent(string text)
        {
            this.text = text;
        }
    }

    public static class GUILayout
    {
        public static bool Button(string text)
        {
            return false;
        }

        public static void Label(string text)
        {
        }
    }

    public static class GUI
    {
        public static bool enabled = true;

        public static void Label(Rect position, string text)
        {
        }
    }
}

namespace UnityEngine.Rendering
{
    public enum IndexFormat
    {
        UInt16 = 0,
        UInt32 = 1,
    }
}

namespace UnityEngine
{
    public interface ISubsystem
    {
        bool running { get; }
    }

    public static class SubsystemManager
    {
        // What the tests pretend is running.
        public static readonly List<ISubsystem> Registered = new List<ISubsystem>();

        public static void GetSubsystems<T>(List<T> subsystems) where T : ISubsystem
        {
            subsystems.Clear();
            foreach (ISubsystem s in Registered)
            {
                if (s is T)
                {
                    subsystems.Add((T)s);
                }
            }
        }
    }
}

namespace UnityEngine.XR
{
    public enum XRNode
    {
        LeftEye = 0,
        RightEye = 1,
        CenterEye = 2,
        Head = 3,
        LeftHand = 4,
        RightHand = 5,
    }

    public struct InputFeatureUsage<T>
    {
        public string name;

        public InputFeatureUsage(string usageName)
        {
            name = usageName;
        }
    }

    public static class CommonUsages
    {
        public static InputFeatureUsage<bool> triggerButton = new InputFeatureUsage<bool>("TriggerButton");
    }

    public struct InputDevice
    {
        internal bool present;
        internal bool trigger;

        public bool isValid
        {
            get { return present; }
        }

        public bool TryGetFeatureValue(InputFeatureUsage<bool> usage, out bool value)
        {
            value = trigger;
            return present;
        }
    }

    public static class InputDevices
    {
        // What the tests pretend the controllers do.
        public static readonly Dictionary<XRNode, bool> Triggers = new Dictionary<XRNode, bool>();

        public static InputDevice GetDeviceAtXRNode(XRNode node)
        {
            bool t;
            bool present = Triggers.TryGetValue(node, out t);
            return new InputDevice { present = present, trigger = t };
        }
    }

    public class XRDisplaySubsystem : ISubsystem
    {
        public bool Running;
        public float RefreshRate;

        public bool running
        {
            get { return Running; }
        }

        public bool TryGetDisplayRefreshRate(out float refreshRate)
        {
            refreshRate = RefreshRate;
            return RefreshRate > 0f;
        }
    }
}

namespace UnityEngine.Events
{
    public class UnityEvent<T0>
    {
        readonly List<Action<T0>> listeners = new List<Action<T0>>();

        public void AddListener(Action<T0> call)
        {
            listeners.Add(call);
        }

        public void Invoke(T0 arg0)
        {
            foreach (Action<T0> a in listeners)
            {
                a(arg0);
            }
        }
    }

    public class UnityEvent
    {
        readonly List<Action> listeners = new List<Action>();

        public void AddListener(Action call)
        {
            listeners.Add(call);
        }

        public void Invoke()
        {
            foreach (Action a in listeners)
            {
                a();
            }
        }
    }
}

namespace UnityEditor
{
    using UnityEngine;

    [AttributeUsage(AttributeTargets.Method)]
    public sealed class MenuItem : Attribute
    {
        public MenuItem(string itemName)
        {
        }

        public MenuItem(string itemName, bool isValidateFunction, int priority)
        {
        }
    }

    public class EditorWindow : ScriptableObject
    {
        public GUIContent titleContent = new GUIContent("");
        public Vector2 minSize;

        public static T GetWindow<T>(bool utility, string title) where T : EditorWindow, new()
        {
            var w = new T();
            w.titleContent = new GUIContent(title);
            return w;
        }

        public void Show()
        {
        }

        public void Repaint()
        {
        }
    }

    [AttributeUsage(AttributeTargets.Class)]
    public sealed class CustomEditor : Attribute
    {
        public CustomEditor(Type inspectedType)
        {
        }
    }

    public class Editor : ScriptableObject
    {
        public Object target;

        public bool DrawDefaultInspector()
        {
            return false;
        }

        public virtual void OnInspectorGUI()
        {
        }

        public void Repaint()
        {
        }
    }

    public enum MessageType
    {
        None,
        Info,
        Warning,
        Error,
    }

    public static class EditorGUILayout
    {
        public static string TextField(string label, string text)
        {
            return text;
        }

        public static float FloatField(string label, float value)
        {
            return value;
        }

        public static System.Enum EnumPopup(string label, System.Enum selected)
        {
            return selected;
        }

        public static void LabelField(string label, string text)
        {
        }

        public static void HelpBox(string message, MessageType type)
        {
        }

        public static void BeginHorizontal()
        {
        }

        public static void EndHorizontal()
        {
        }

        public static Rect GetControlRect()
        {
            return new Rect();
        }
    }

    public static class EditorGUI
    {
        public static void ProgressBar(Rect position, float value, string text)
        {
        }
    }

    public static class EditorUtility
    {
        public static string OpenFilePanel(string title, string directory, string extension)
        {
            return "";
        }

        public static string OpenFolderPanel(string title, string folder, string defaultName)
        {
            return "";
        }

        public static void RevealInFinder(string path)
        {
        }

        public static readonly List<string> Dialogs = new List<string>();

        public static bool DisplayDialog(string title, string message, string ok)
        {
            Dialogs.Add(message);
            return true;
        }
    }

    public static class SessionState
    {
        // One editor session: what a domain reload keeps (the tests' "reload" keeps it too).
        static readonly Dictionary<string, object> Values = new Dictionary<string, object>();

        public static string GetString(string key, string defaultValue)
        {
            object v;
            return Values.TryGetValue(key, out v) && v is string ? (string)v : defaultValue;
        }

        public static void SetString(string key, string value)
        {
            Values[key] = value;
        }

        public static void EraseString(string key)
        {
            Values.Remove(key);
        }

        public static int GetInt(string key, int defaultValue)
        {
            object v;
            return Values.TryGetValue(key, out v) && v is int ? (int)v : defaultValue;
        }

        public static void SetInt(string key, int value)
        {
            Values[key] = value;
        }

        public static void EraseInt(string key)
        {
            Values.Remove(key);
        }

        public static float GetFloat(string key, float defaultValue)
        {
            object v;
            return Values.TryGetValue(key, out v) && v is float ? (float)v : defaultValue;
        }

        public static void SetFloat(string key, float value)
        {
            Values[key] = value;
        }
    }

    public static class PrefabUtility
    {
        public static readonly Dictionary<string, GameObject> Saved = new Dictionary<string, GameObject>();

        public static GameObject SaveAsPrefabAsset(GameObject instanceRoot, string assetPath)
        {
            if (!assetPath.StartsWith("Assets/") || !assetPath.EndsWith(".prefab"))
            {
                throw new ArgumentException("a prefab path is Assets/....prefab: " + assetPath);
            }
            Saved[assetPath] = instanceRoot;
            return instanceRoot;
        }
    }

    public static class Undo
    {
        public static void RegisterCreatedObjectUndo(Object objectToUndo, string name)
        {
        }
    }

    public static class Selection
    {
        public static GameObject activeGameObject;
    }

    public static class EditorPrefs
    {
        static readonly Dictionary<string, string> Values = new Dictionary<string, string>();

        public static string GetString(string key, string defaultValue)
        {
            string v;
            return Values.TryGetValue(key, out v) ? v : defaultValue;
        }

        public static void SetString(string key, string value)
        {
            Values[key] = value;
        }
    }

    public static class AssetDatabase
    {
        public static int Refreshes;
        public static readonly Dictionary<string, Object> Created = new Dictionary<string, Object>();
        public static int Saves;

        public static void Refresh()
        {
            Refreshes++;
        }

        public static void CreateAsset(Object asset, string path)
        {
            if (!path.StartsWith("Assets/"))
            {
                throw new ArgumentException("asset paths start with Assets/: " + path);
            }
            Created[path] = asset;
        }

        public static void SaveAssets()
        {
            Saves++;
        }
    }

    public static class EditorApplication
    {
        public delegate void CallbackFunction();

        public static CallbackFunction update;

        public static bool isPlaying;
    }
}
