"""Teaching by demonstration: what the Kinect + Myo demonstrations become before learning.

After Li, Zhong, Yang, Yang, "An Incremental Learning Framework to Enhance Teaching by Demonstration Based on
Multimodal Sensor Fusion" (Front. Neurorobot. 2020).
"""
