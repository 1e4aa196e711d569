// The part of NUnit's API that unity-package/Tests uses (Unity's test runner brings the real
// NUnit; none is reachable here): enough to compile those tests unchanged and run them with
// PackageTestRunner.cs. Assertion failures throw AssertionException, Assert.Ignore
// IgnoreException, as NUnit's do.
using System;

namespace NUnit.Framework
{
    [AttributeUsage(AttributeTargets.Class)]
    public sealed class TestFixtureAttribute : Attribute
    {
    }

    [AttributeUsage(AttributeTargets.Method)]
    public sealed class TestAttribute : Attribute
    {
    }

    public sealed class AssertionException : Exception
    {
        public AssertionException(string message) : base(message)
        {
        }
    }

    public sealed class IgnoreException : Exception
    {
        public IgnoreException(string message) : base(message)
        {
        }
    }

    public static class Assert
    {
        public static void IsTrue(bool condition, string message)
        {
            if (!condition)
            {
                throw new AssertionException("expected true: " + message);
            }
        }

        public static void IsTrue(bool condition)
        {
            IsTrue(condition, "");
        }

        public static void IsFalse(bool condition)
        {
            IsTrue(!condition, "expected false");
        }

        public static void IsNull(object anObject)
        {
            IsTrue(anObject == null, "expected null, got " + anObject);
        }

        public static void AreEqual(double expected, double actual, double delta)
        {
            IsTrue(Math.Abs(expected - actual) <= delta, "expected " + expected + " +/- " + delta + ", got " + actual);
        }

        public static void AreEqual(object expected, object actual)
        {
            IsTrue(Equals(expected, actual), "expected " + expected + ", got " + actual);
        }

        public static void Ignore(string message)
        {
            throw new IgnoreException(message);
        }
    }
}
