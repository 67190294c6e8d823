"""gatepose.labelling: projection labels (MoCap gate poses -> corner keypoints) with 3D occlusion."""
