# A frame's matches to one earlier frame.
FrameRef earlier
Match[] matches
