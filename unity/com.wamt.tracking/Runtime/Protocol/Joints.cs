namespace Wamt.Protocol
{
    /// <summary>wamt's canonical skeleton: OpenNI's 24 joints in FAAST/VRPN station order.</summary>
    public static class Joints
    {
        public const int Count = 24;
        public const int Waist = 3;

        /// <summary>Joint names; station i of a FAAST/VRPN tracker is joint i.</summary>
        public static readonly string[] Names =
        {
            "head", "neck", "torso", "waist",
            "left_collar", "left_shoulder", "left_elbow", "left_wrist", "left_hand", "left_fingertip",
            "right_collar", "right_shoulder", "right_elbow", "right_wrist", "right_hand", "right_fingertip",
            "left_hip", "left_knee", "left_ankle", "left_foot",
            "right_hip", "right_knee", "right_ankle", "right_foot",
        };

        /// <summary>Index of each joint's parent, -1 for the root (waist).</summary>
        public static readonly int[] Parents =
        {
            1, 2, 3, -1, 1, 4, 5, 6, 7, 8, 1, 10, 11, 12, 13, 14, 3, 16, 17, 18, 3, 20, 21, 22,
        };

        public static int IndexOf(string name)
        {
            return System.Array.IndexOf(Names, name);
        }
    }
}
