using System.Collections.Generic;
using NUnit.Framework;

namespace Wamt.Protocol.Tests
{
    public class PeopleTableTests
    {
        private static TrackingFrame Frame(long sequence, params long[] ids)
        {
            var frame = new TrackingFrame { Sequence = sequence, Users = ids.Length };
            foreach (var id in ids)
            {
                frame.PoseFor(id);
            }
            return frame;
        }

        [Test]
        public void AnUntrackedJointKeepsItsLastValue()
        {
            var table = new PeopleTable();
            var first = Frame(1, 7);
            first.People[7].Positions[0] = new Vec3(1f, 2f, 3f);
            first.People[7].PositionConfidence[0] = 1f;
            table.Apply(first, new List<long>(), new List<long>());
            table.Apply(Frame(2, 7), new List<long>(), new List<long>());
            var person = table.People[7];
            Assert.AreEqual(2, person.Sequence);
            Assert.IsTrue(person.HasPosition[0]);
            Assert.AreEqual(-3f, person.Positions[0].Z);
            Assert.IsFalse(person.HasRotation[0], "never tracked: the driver keeps the rest pose");
        }

        [Test]
        public void PeopleAppearingAndLeavingAreReported()
        {
            var table = new PeopleTable();
            var added = new List<long>();
            var removed = new List<long>();
            table.Apply(Frame(1, 4, 5), added, removed);
            table.Apply(Frame(2, 5, 6), added, removed);
            Assert.AreEqual(new long[] { 4, 5, 6 }, added.ToArray());
            Assert.AreEqual(new long[] { 4 }, removed.ToArray());
            table.Clear(removed);
            Assert.AreEqual(0, table.People.Count);
        }
    }
}
