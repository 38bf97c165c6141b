using System.Collections.Generic;

namespace Wamt.Protocol
{
    /// <summary>The people of the latest complete frame, each with its keep-last joints.</summary>
    public sealed class PeopleTable
    {
        public readonly Dictionary<long, TrackedPerson> People = new Dictionary<long, TrackedPerson>();

        /// <summary>Applies a complete frame; fills the ids that appeared and those that left.</summary>
        public void Apply(TrackingFrame frame, List<long> added, List<long> removed)
        {
            RemoveAbsent(frame.People, removed);
            foreach (var pose in frame.People.Values)
            {
                TrackedPerson person;
                if (!People.TryGetValue(pose.Id, out person))
                {
                    person = new TrackedPerson(pose.Id);
                    People[pose.Id] = person;
                    added.Add(pose.Id);
                }
                person.Update(pose, frame.Sequence);
            }
        }

        /// <summary>Removes everyone (the stream went silent); fills the ids removed.</summary>
        public void Clear(List<long> removed)
        {
            RemoveAbsent(new Dictionary<long, PersonPose>(), removed);
        }

        private void RemoveAbsent(Dictionary<long, PersonPose> present, List<long> removed)
        {
            var gone = new List<long>();
            foreach (var id in People.Keys)
            {
                if (!present.ContainsKey(id))
                {
                    gone.Add(id);
                }
            }
            foreach (var id in gone)
            {
                People.Remove(id);
                removed.Add(id);
            }
        }
    }
}
