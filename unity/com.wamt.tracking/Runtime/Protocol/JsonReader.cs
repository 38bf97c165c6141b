using System;
using System.Collections.Generic;
using System.Globalization;
using System.Text;

namespace Wamt.Protocol
{
    /// <summary>
    /// A small strict JSON (RFC 8259) reader: objects become Dictionary&lt;string, object&gt;,
    /// arrays List&lt;object&gt;, integers long (ids are int64), other numbers double, null null. Unity's JsonUtility cannot read the
    /// stream's arrays of mixed numbers and nulls, and the protocol must not depend on a package.
    /// </summary>
    public sealed class JsonReader
    {
        private readonly string _text;
        private int _at;

        private JsonReader(string text)
        {
            _text = text;
        }

        /// <summary>Parses one document; throws FormatException naming the offset of a fault.</summary>
        public static object Parse(string text)
        {
            var reader = new JsonReader(text);
            var value = reader.Value();
            reader.SkipSpace();
            if (reader._at != text.Length)
            {
                throw reader.Fault("trailing characters");
            }
            return value;
        }

        private object Value()
        {
            SkipSpace();
            if (_at >= _text.Length)
            {
                throw Fault("unexpected end");
            }
            switch (_text[_at])
            {
                case '{': return Object();
                case '[': return Array();
                case '"': return String();
                case 't': return Literal("true", true);
                case 'f': return Literal("false", false);
                case 'n': return Literal("null", null);
                default: return Number();
            }
        }

        private Dictionary<string, object> Object()
        {
            var result = new Dictionary<string, object>();
            _at++;
            SkipSpace();
            if (Peek('}'))
            {
                return result;
            }
            do
            {
                SkipSpace();
                var key = String();
                SkipSpace();
                Expect(':');
                result[key] = Value();
                SkipSpace();
            } while (Peek(','));
            Expect('}');
            return result;
        }

        private List<object> Array()
        {
            var result = new List<object>();
            _at++;
            SkipSpace();
            if (Peek(']'))
            {
                return result;
            }
            do
            {
                result.Add(Value());
                SkipSpace();
            } while (Peek(','));
            Expect(']');
            return result;
        }

        private string String()
        {
            Expect('"');
            var result = new StringBuilder();
            while (_at < _text.Length && _text[_at] != '"')
            {
                var c = _text[_at++];
                if (c != '\\')
                {
                    result.Append(c);
                    continue;
                }
                if (_at >= _text.Length)
                {
                    throw Fault("unfinished escape");
                }
                var e = _text[_at++];
                switch (e)
                {
                    case 'b': result.Append('\b'); break;
                    case 'f': result.Append('\f'); break;
                    case 'n': result.Append('\n'); break;
                    case 'r': result.Append('\r'); break;
                    case 't': result.Append('\t'); break;
                    case 'u':
                        if (_at + 4 > _text.Length)
                        {
                            throw Fault("short \\u escape");
                        }
                        result.Append((char)int.Parse(_text.Substring(_at, 4), NumberStyles.HexNumber));
                        _at += 4;
                        break;
                    default: result.Append(e); break;
                }
            }
            Expect('"');
            return result.ToString();
        }

        private object Number()
        {
            var start = _at;
            while (_at < _text.Length && "+-0123456789.eE".IndexOf(_text[_at]) >= 0)
            {
                _at++;
            }
            var text = _text.Substring(start, _at - start);
            long integer;
            if (long.TryParse(text, NumberStyles.AllowLeadingSign, CultureInfo.InvariantCulture, out integer))
            {
                return integer;
            }
            double value;
            if (start == _at || !double.TryParse(text, NumberStyles.Float,
                    CultureInfo.InvariantCulture, out value))
            {
                throw Fault("expected a value");
            }
            return value;
        }

        private object Literal(string word, object value)
        {
            if (string.CompareOrdinal(_text, _at, word, 0, word.Length) != 0)
            {
                throw Fault("expected " + word);
            }
            _at += word.Length;
            return value;
        }

        private void SkipSpace()
        {
            while (_at < _text.Length && " \t\r\n".IndexOf(_text[_at]) >= 0)
            {
                _at++;
            }
        }

        private bool Peek(char c)
        {
            if (_at < _text.Length && _text[_at] == c)
            {
                _at++;
                return true;
            }
            return false;
        }

        private void Expect(char c)
        {
            if (!Peek(c))
            {
                throw Fault("expected '" + c + "'");
            }
        }

        private FormatException Fault(string what)
        {
            return new FormatException("JSON: " + what + " at offset " + _at);
        }
    }
}
