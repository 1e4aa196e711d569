// A minimal test runner for the C# tests (no NUnit here): named cases, "N passed, N failed".
using System;
using System.Collections.Generic;

namespace VrProps.Tests
{
    internal sealed class TestKit
    {
        int passed;
        int failed;
        readonly List<string> failures = new List<string>();

        internal void Case(string name, Action body)
        {
            try
            {
                body();
                passed++;
                Console.WriteLine("ok   " + name);
            }
            catch (Exception e)
            {
                failed++;
                failures.Add(name);
                Console.WriteLine("FAIL " + name + ": " + e);
            }
        }

        internal static void True(bool condition, string what)
        {
            if (!condition)
            {
                throw new Exception("expected: " + what);
            }
        }

        internal static void Near(double actual, double expected, double tolerance, string what)
        {
            if (!(Math.Abs(actual - expected) <= tolerance))
            {
                throw new Exception(what + ": " + actual + " is not within " + tolerance + " of " + expected);
            }
        }

        /// <summary>Runs body, which must throw exactly T (not a subclass); returns it.</summary>
        internal static T Throws<T>(Action body, string what) where T : Exception
        {
            try
            {
                body();
            }
            catch (Exception e)
            {
                if (e.GetType() == typeof(T))
                {
                    return (T)e;
                }
                throw new Exception(what + ": expected " + typeof(T).Name + " but got " + e.GetType().Name + ": " + e.Message);
            }
            throw new Exception(what + ": expected " + typeof(T).Name + " but nothing was thrown");
        }

        internal static VrPropsException ThrowsStatus(Action body, VrPropsStatus status, string what)
        {
            VrPropsException e = Throws<VrPropsException>(body, what);
            if (e.Status != status)
            {
                throw new Exception(what + ": expected status " + status + " but got " + e.Status + ": " + e.Message);
            }
            return e;
        }

        /// <summary>Prints the summary line and returns the exit code.</summary>
        internal int Finish()
        {
            Console.WriteLine(passed + " passed, " + failed + " failed");
            foreach (string f in failures)
            {
                Console.WriteLine("failed: " + f);
            }
            return failed == 0 && passed > 0 ? 0 : 1;
        }
    }
}
