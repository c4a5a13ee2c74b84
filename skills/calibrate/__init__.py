"""Hand-eye calibration: where a world-fixed camera is, from views of a ChArUco board carried by the arm.

``board`` detects the board and its pose in a frame, ``handeye`` solves for the camera pose from paired robot and
board poses (OpenCV), ``views`` chooses safe, collision-free arm poses that show the board, ``run`` moves the arm
through them and writes the result.
"""
