using System;
using UnityEngine;
using Wamt.Protocol;

namespace Wamt.Tracking
{
    /// <summary>Which HumanBodyBones each canonical joint drives, by bone name.</summary>
    public static class HumanoidBoneMap
    {
        // A joint's rotation turns the segment starting at it: left_shoulder turns the upper arm.
        private static readonly string[] BoneNames =
        {
            "Head", "Neck", "Spine", "Hips",
            "LeftShoulder", "LeftUpperArm", "LeftLowerArm", "LeftHand", null, null,
            "RightShoulder", "RightUpperArm", "RightLowerArm", "RightHand", null, null,
            "LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "LeftToes",
            "RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToes",
        };

        /// <summary>The bone joint j drives, or null when it has none.</summary>
        public static HumanBodyBones? BoneOf(int joint)
        {
            var name = BoneNames[joint];
            return name == null ? (HumanBodyBones?)null : (HumanBodyBones)Enum.Parse(typeof(HumanBodyBones), name);
        }
    }
}
