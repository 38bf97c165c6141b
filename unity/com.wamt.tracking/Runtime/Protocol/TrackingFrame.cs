using System.Collections.Generic;

namespace Wamt.Protocol
{
    /// <summary>One fused frame of a node: every person it saw at one instant.</summary>
    public sealed class TrackingFrame
    {
        public string Node = "";
        public long Sequence;
        /// <summary>Unix seconds when the poses were true.</summary>
        public double Time;
        /// <summary>People in the whole frame; complete once People holds all of them.</summary>
        public int Users;
        public readonly Dictionary<long, PersonPose> People = new Dictionary<long, PersonPose>();

        public PersonPose PoseFor(long id)
        {
            PersonPose pose;
            if (!People.TryGetValue(id, out pose))
            {
                pose = new PersonPose(id);
                People[id] = pose;
            }
            return pose;
        }
    }
}
