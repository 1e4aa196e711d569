// Runs the package's Unity Test Framework tests (unity-package/Tests) outside Unity: every public
// [Test] method of every [TestFixture] in the assemblies given, each on a fresh instance; prints
// "N passed, N failed" (ignored tests are counted apart). Run by tests/csharp_bindings.rs:
//   mono package_tests.exe ASSEMBLY...
using System;
using System.Reflection;
using NUnit.Framework;

namespace VrProps.Tests
{
    internal static class PackageTestRunner
    {
        static int Main(string[] args)
        {
            int passed = 0, failed = 0, ignored = 0;
            foreach (string path in args)
            {
                foreach (Type type in Assembly.LoadFrom(path).GetTypes())
                {
                    if (type.GetCustomAttributes(typeof(TestFixtureAttribute), false).Length == 0)
                    {
                        continue;
                    }
                    foreach (MethodInfo m in type.GetMethods(BindingFlags.Public | BindingFlags.Instance))
                    {
                        if (m.GetCustomAttributes(typeof(TestAttribute), false).Length == 0)
                        {
                            continue;
                        }
                        string name = type.Name + "." + m.Name;
                        try
                        {
                            m.Invoke(Activator.CreateInstance(type), null);
                            passed++;
                            Console.WriteLine("ok   " + name);
                        }
                        catch (TargetInvocationException e) when (e.InnerException is IgnoreException)
                        {
                            ignored++;
                            Console.WriteLine("skip " + name + ": " + e.InnerException.Message);
                        }
                        catch (TargetInvocationException e)
                        {
                            failed++;
                            Console.WriteLine("FAIL " + name + ": " + e.InnerException);
                        }
                    }
                }
            }
            Console.WriteLine(ignored + " ignored");
            Console.WriteLine(passed + " passed, " + failed + " failed");
            return failed == 0 ? 0 : 1;
        }
    }
}
