#!/usr/bin/env python3
"""Writes the missing .meta files of unity-package/ (existing ones are never changed, so GUIDs
stay stable). A new asset's GUID is the MD5 of "vrprops:" + its path in the package, so reruns
agree. Folders ending in ~ and hidden files are skipped (Unity does not import them). The native
plugins (built by scripts/unity-plugin.sh, not committed) get PluginImporter settings.
Usage: python3 scripts/unity-meta.py   (tests/csharp_bindings.rs checks the result)"""
import hashlib
import os
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "unity-package")
PLUGINS = {
    "Plugins/Linux/x86_64/libvrprops.so": "Linux",
    "Plugins/Linux/x86_64/libonnxruntime.so": "Linux",
}

TAIL = "  userData: \n  assetBundleName: \n  assetBundleVariant: \n"


def guid(rel):
    return hashlib.md5(("vrprops:" + rel).encode()).hexdigest()


def plugin_meta(g):
    return (
        "fileFormatVersion: 2\nguid: %s\nPluginImporter:\n  externalObjects: {}\n  serializedVersion: 2\n"
        "  iconMap: {}\n  executionOrder: {}\n  defineConstraints: []\n  isPreloaded: 0\n  isOverridable: 0\n"
        "  isExplicitlyReferenced: 0\n  validateReferences: 1\n  platformData:\n"
        "  - first:\n      : Any\n    second:\n      enabled: 0\n      settings:\n"
        "        Exclude Editor: 0\n        Exclude Linux64: 0\n        Exclude OSXUniversal: 1\n"
        "        Exclude Win: 1\n        Exclude Win64: 1\n"
        "  - first:\n      Editor: Editor\n    second:\n      enabled: 1\n      settings:\n"
        "        CPU: x86_64\n        DefaultValueInitialized: true\n        OS: Linux\n"
        "  - first:\n      Standalone: Linux64\n    second:\n      enabled: 1\n      settings:\n        CPU: x86_64\n"
        "  - first:\n      Standalone: OSXUniversal\n    second:\n      enabled: 0\n      settings:\n        CPU: None\n"
        "  - first:\n      Standalone: Win\n    second:\n      enabled: 0\n      settings:\n        CPU: None\n"
        "  - first:\n      Standalone: Win64\n    second:\n      enabled: 0\n      settings:\n        CPU: None\n"
        % g
    ) + TAIL


def meta(rel, is_dir):
    g = guid(rel)
    if rel in PLUGINS:
        return plugin_meta(g)
    head = "fileFormatVersion: 2\nguid: %s\n" % g
    if is_dir:
        return head + "folderAsset: yes\nDefaultImporter:\n  externalObjects: {}\n" + TAIL
    ext = os.path.splitext(rel)[1]
    if ext == ".cs":
        return head + (
            "MonoImporter:\n  externalObjects: {}\n  serializedVersion: 2\n  defaultReferences: []\n"
            "  executionOrder: 0\n  icon: {instanceID: 0}\n"
        ) + TAIL
    if ext == ".asmdef":
        return head + "AssemblyDefinitionImporter:\n  externalObjects: {}\n" + TAIL
    if rel == "package.json":
        return head + "PackageManifestImporter:\n  externalObjects: {}\n" + TAIL
    if ext in (".md", ".txt", ".json"):
        return head + "TextScriptImporter:\n  externalObjects: {}\n" + TAIL
    return head + "DefaultImporter:\n  externalObjects: {}\n" + TAIL


def assets():
    out = []
    for d, dirs, files in os.walk(ROOT):
        dirs[:] = sorted(x for x in dirs if not x.endswith("~") and not x.startswith("."))
        for x in dirs:
            out.append((os.path.relpath(os.path.join(d, x), ROOT), True))
        for f in sorted(files):
            if f.startswith(".") or f.endswith(".meta"):
                continue
            out.append((os.path.relpath(os.path.join(d, f), ROOT), False))
    for p in PLUGINS:
        out.append((p, False))
    return sorted(set(out))


def main():
    written = 0
    for rel, is_dir in assets():
        path = os.path.join(ROOT, rel) + ".meta"
        if os.path.exists(path):
            continue
        with open(path + ".part", "w") as f:
            f.write(meta(rel, is_dir))
        os.replace(path + ".part", path)
        written += 1
        print("wrote", os.path.relpath(path, ROOT))
    print("unity-meta: %d new .meta files" % written, file=sys.stderr)


if __name__ == "__main__":
    main()
