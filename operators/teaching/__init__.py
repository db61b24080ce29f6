"""Teaching by demonstration (paper 002): what the Kinect + Myo demonstrations become before learning."""
