using UnityEngine;
using Wamt.Protocol;

namespace Wamt.Tracking
{
    /// <summary>
    /// Drives a humanoid Animator from one tracked person in LateUpdate (after animation).
    /// Calibration: the avatar stands in its T-pose when enabled; each bone keeps the offset
    /// between wamt's rest pose and its own: bone = space * tracked * restTurn * offset.
    /// </summary>
    [RequireComponent(typeof(Animator))]
    public sealed class HumanoidDriver : MonoBehaviour
    {
        public WamtReceiver receiver;
        public long personId = -1;
        [Tooltip("The tracking space: wamt's world origin and axes; none = the scene's")]
        public Transform trackingSpace;
        public bool driveHipsPosition = true;

        private readonly Transform[] _bones = new Transform[Joints.Count];
        private readonly Quaternion[] _offsets = new Quaternion[Joints.Count];

        private void Start()
        {
            var animator = GetComponent<Animator>();
            var restTurn = ToUnity(Handedness.RestTurnY);
            for (var j = 0; j < Joints.Count; j++)
            {
                var bone = HumanoidBoneMap.BoneOf(j);
                _bones[j] = bone.HasValue ? animator.GetBoneTransform(bone.Value) : null;
                if (_bones[j] != null)
                {
                    _offsets[j] = restTurn * Quaternion.Inverse(SpaceRotation()) * _bones[j].rotation;
                }
            }
        }

        private void LateUpdate()
        {
            TrackedPerson person;
            if (receiver == null || !receiver.People.People.TryGetValue(personId, out person))
            {
                return;
            }
            var space = SpaceRotation();
            // Parents before children in canonical order: waist first, then the chains.
            foreach (var j in Order)
            {
                if (_bones[j] == null || !person.HasRotation[j])
                {
                    continue;
                }
                _bones[j].rotation = space * ToUnity(person.Rotations[j]) * _offsets[j];
            }
            if (driveHipsPosition && _bones[Joints.Waist] != null && person.HasPosition[Joints.Waist])
            {
                var p = person.Positions[Joints.Waist];
                var local = new Vector3(p.X, p.Y, p.Z);
                _bones[Joints.Waist].position = trackingSpace == null ? local : trackingSpace.TransformPoint(local);
            }
        }

        private static readonly int[] Order = { 3, 2, 1, 0, 4, 5, 6, 7, 10, 11, 12, 13, 16, 17, 18, 19, 20, 21, 22, 23 };

        private Quaternion SpaceRotation()
        {
            return trackingSpace == null ? Quaternion.identity : trackingSpace.rotation;
        }

        private static Quaternion ToUnity(Quat q)
        {
            return new Quaternion(q.X, q.Y, q.Z, q.W);
        }
    }
}
