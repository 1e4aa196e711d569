// vrprops editor: the `--progress json` lines of the command-line tool. No UnityEditor dependency.
using System;
using System.Collections.Generic;
using System.Globalization;
using System.Text;

namespace VrProps.EditorTools
{
    /// <summary>
    /// One progress line of <c>vrprops build --progress json</c>: a JSON object per line with
    /// <c>stage</c> (string), <c>fraction</c> (0..1 within the stage, or of the whole build for
    /// stage "build"), optional <c>eta_s</c> (seconds or null) and <c>message</c>; other keys are kept
    /// in <see cref="Fields"/>.
    /// </summary>
    public sealed class BuildProgress
    {
        /// <summary>The stage ("import", "simulate", "align", "blendshapes", "dataset", "train", "package", "build", "done").</summary>
        public string Stage = "";
        /// <summary>Progress in [0, 1], or NaN when the line has none.</summary>
        public double Fraction = double.NaN;
        /// <summary>Estimated seconds left, or NaN.</summary>
        public double EtaSeconds = double.NaN;
        /// <summary>Fraction of the whole build done, in [0, 1] (NaN when the line has none).</summary>
        public double Overall = double.NaN;
        /// <summary>A human message, or empty.</summary>
        public string Message = "";
        /// <summary>Every top-level key: strings, doubles, bools, null, or nested dictionaries and lists.</summary>
        public Dictionary<string, object> Fields = new Dictionary<string, object>();

        /// <summary>Parses one line; false (progress null) for anything that is not a JSON object.</summary>
        public static bool TryParse(string line, out BuildProgress progress)
        {
            progress = null;
            if (line == null)
            {
                return false;
            }
            var p = new Parser(line);
            object value;
            if (!p.TryValue(out value) || !p.AtEnd())
            {
                return false;
            }
            var obj = value as Dictionary<string, object>;
            if (obj == null)
            {
                return false;
            }
            var r = new BuildProgress { Fields = obj };
            object v;
            if (obj.TryGetValue("stage", out v) && v is string)
            {
                r.Stage = (string)v;
            }
            if (obj.TryGetValue("fraction", out v) && v is double)
            {
                r.Fraction = Math.Max(0.0, Math.Min(1.0, (double)v));
            }
            if (obj.TryGetValue("overall", out v) && v is double)
            {
                r.Overall = Math.Max(0.0, Math.Min(1.0, (double)v));
            }
            if (obj.TryGetValue("eta_s", out v) && v is double)
            {
                r.EtaSeconds = (double)v;
            }
            if (obj.TryGetValue("message", out v) && v is string)
            {
                r.Message = (string)v;
            }
            progress = r;
            return true;
        }

        /// <summary>A recursive-descent JSON reader (RFC 8259), depth-limited.</summary>
        sealed class Parser
        {
            readonly string s;
            int i;
            int depth;

            internal Parser(string s)
            {
                this.s = s;
            }

            void Skip()
            {
                while (i < s.Length && (s[i] == ' ' || s[i] == '\t' || s[i] == '\r' || s[i] == '\n'))
                {
                    i++;
                }
            }

            internal bool AtEnd()
            {
                Skip();
                return i == s.Length;
            }

            internal bool TryValue(out object value)
            {
                value = null;
                Skip();
                if (i >= s.Length || depth > 64)
                {
                    return false;
                }
                char c = s[i];
                if (c == '{')
                {
                    return TryObject(out value);
                }
                if (c == '[')
                {
                    return TryArray(out value);
                }
                if (c == '"')
                {
                    string str;
                    bool ok = TryString(out str);
                    value = str;
                    return ok;
                }
                if (Literal("true"))
                {
                    value = true;
                    return true;
                }
                if (Literal("false"))
                {
                    value = false;
                    return true;
                }
                if (Literal("null"))
                {
                    return true;
                }
                return TryNumber(out value);
            }

            bool Literal(string word)
            {
                if (string.CompareOrdinal(s, i, word, 0, word.Length) == 0)
                {
                    i += word.Length;
                    return true;
                }
                return false;
            }

            bool TryObject(out object value)
            {
                value = null;
                var d = new Dictionary<string, object>();
                i++;
                depth++;
                Skip();
                if (i < s.Length && s[i] == '}')
                {
                    i++;
                    depth--;
                    value = d;
                    return true;
                }
                while (true)
                {
                    Skip();
                    string key;
                    if (i >= s.Length || s[i] != '"' || !TryString(out key))
                    {
                        return false;
                    }
                    Skip();
                    if (i >= s.Length || s[i] != ':')
                    {
                        return false;
                    }
                    i++;
                    object v;
                    if (!TryValue(out v))
                    {
                        return false;
                    }
                    d[key] = v;
                    Skip();
                    if (i < s.Length && s[i] == ',')
                    {
                        i++;
                        continue;
                    }
                    if (i < s.Length && s[i] == '}')
                    {
                        i++;
                        depth--;
                        value = d;
                        return true;
                    }
                    return false;
                }
            }

            bool TryArray(out object value)
            {
                value = null;
                var l = new List<object>();
                i++;
                depth++;
                Skip();
                if (i < s.Length && s[i] == ']')
                {
                    i++;
                    depth--;
                    value = l;
                    return true;
                }
                while (true)
                {
                    object v;
                    if (!TryValue(out v))
                    {
                        return false;
                    }
                    l.Add(v);
                    Skip();
                    if (i < s.Length && s[i] == ',')
                    {
                        i++;
                        continue;
                    }
                    if (i < s.Length && s[i] == ']')
                    {
                        i++;
                        depth--;
                        value = l;
                        return true;
                    }
                    return false;
                }
            }

            bool TryString(out string value)
            {
                value = null;
                var b = new StringBuilder();
                i++;
                while (i < s.Length)
                {
                    char c = s[i++];
                    if (c == '"')
                    {
                        value = b.ToString();
                        return true;
                    }
                    if (c != '\\')
                    {
                        b.Append(c);
                        continue;
                    }
                    if (i >= s.Length)
                    {
                        return false;
                    }
                    char e = s[i++];
                    switch (e)
                    {
                        case '"': b.Append('"'); break;
                        case '\\': b.Append('\\'); break;
                        case '/': b.Append('/'); break;
                        case 'b': b.Append('\b'); break;
                        case 'f': b.Append('\f'); break;
                        case 'n': b.Append('\n'); break;
                        case 'r': b.Append('\r'); break;
                        case 't': b.Append('\t'); break;
                        case 'u':
                            int code;
                            if (i + 4 > s.Length || !int.TryParse(s.Substring(i, 4), NumberStyles.HexNumber, CultureInfo.InvariantCulture, out code))
                            {
                                return false;
                            }
                            b.Append((char)code);
                            i += 4;
                            break;
                        default:
                            return false;
                    }
                }
                return false;
            }

            bool TryNumber(out object value)
            {
                value = null;
                int start = i;
                while (i < s.Length && "+-0123456789.eE".IndexOf(s[i]) >= 0)
                {
                    i++;
                }
                double d;
                if (i == start || !double.TryParse(s.Substring(start, i - start), NumberStyles.Float, CultureInfo.InvariantCulture, out d))
                {
                    return false;
                }
                value = d;
                return true;
            }
        }
    }
}
