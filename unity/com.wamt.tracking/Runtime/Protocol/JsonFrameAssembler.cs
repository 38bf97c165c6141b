using System;
using System.Collections.Generic;
using System.Globalization;
using System.Text;

namespace Wamt.Protocol
{
    /// <summary>
    /// Reassembles frames from the udp-json stream (docs/json.md): one JSON document per datagram,
    /// a frame split into parts [k, n], a person possibly split into joint ranges.
    /// </summary>
    public sealed class JsonFrameAssembler
    {
        public const int Version = 1;
        /// <summary>Unfinished frames kept at most; older ones lost a part to UDP.</summary>
        public const int MaxPending = 8;

        /// <summary>Datagrams that were not a version-1 frame document.</summary>
        public int Rejected { get; private set; }

        private readonly List<Pending> _pending = new List<Pending>();

        private sealed class Pending
        {
            public TrackingFrame Frame;
            public bool[] Parts;
        }

        /// <summary>Feeds one datagram; returns the frame it completes, or null.</summary>
        public TrackingFrame Push(byte[] datagram, int length)
        {
            Dictionary<string, object> doc;
            try
            {
                doc = JsonReader.Parse(Encoding.UTF8.GetString(datagram, 0, length)) as Dictionary<string, object>;
                if (doc == null || Long(doc["version"]) != Version)
                {
                    Rejected++;
                    return null;
                }
                return Add(doc);
            }
            catch (Exception e) when (e is FormatException || e is InvalidCastException || e is KeyNotFoundException
                                      || e is ArgumentOutOfRangeException || e is IndexOutOfRangeException)
            {
                Rejected++;
                return null;
            }
        }

        private TrackingFrame Add(Dictionary<string, object> doc)
        {
            var node = (string)doc["node"];
            var sequence = Long(doc["frame"]);
            var part = (List<object>)doc["part"];
            var pending = _pending.Find(p => p.Frame.Node == node && p.Frame.Sequence == sequence);
            if (pending == null)
            {
                pending = new Pending
                {
                    Frame = new TrackingFrame
                    {
                        Node = node, Sequence = sequence, Time = Convert.ToDouble(doc["time"], CultureInfo.InvariantCulture), Users = (int)Long(doc["users"]),
                    },
                    Parts = new bool[(int)Long(part[1])],
                };
                _pending.Add(pending);
                if (_pending.Count > MaxPending)
                {
                    _pending.RemoveAt(0);
                }
            }
            pending.Parts[(int)Long(part[0])] = true;
            foreach (Dictionary<string, object> person in (List<object>)doc["people"])
            {
                AddPerson(pending.Frame, person);
            }
            if (Array.IndexOf(pending.Parts, false) >= 0)
            {
                return null;
            }
            _pending.RemoveAll(p => p.Frame.Node == node && p.Frame.Sequence <= sequence);
            return pending.Frame;
        }

        private static void AddPerson(TrackingFrame frame, Dictionary<string, object> person)
        {
            var pose = frame.PoseFor(Long(person["id"]));
            var span = (List<object>)person["joints"];
            var first = (int)Long(span[0]);
            var position = (List<object>)person["position"];
            var rotation = (List<object>)person["rotation"];
            var confidence = (List<object>)person["confidence"];
            var rotationConfidence = (List<object>)person["rotation_confidence"];
            for (var k = 0; k < (int)Long(span[1]); k++)
            {
                var j = first + k;
                if (position[3 * k] != null)
                {
                    pose.Positions[j] = new Vec3(F(position[3 * k]), F(position[3 * k + 1]), F(position[3 * k + 2]));
                    pose.PositionConfidence[j] = F(confidence[k]);
                }
                if (rotation[4 * k] != null)
                {
                    pose.Rotations[j] = new Quat(F(rotation[4 * k]), F(rotation[4 * k + 1]), F(rotation[4 * k + 2]),
                        F(rotation[4 * k + 3])).Normalized();
                    pose.RotationConfidence[j] = F(rotationConfidence[k]);
                }
            }
        }

        /// <summary>An integer field; a whole number written as a fraction is refused.</summary>
        private static long Long(object value)
        {
            if (value is long)
            {
                return (long)value;
            }
            throw new FormatException("JSON: expected an integer, got " + value);
        }

        private static float F(object value)
        {
            return (float)Convert.ToDouble(value, CultureInfo.InvariantCulture);
        }
    }
}
