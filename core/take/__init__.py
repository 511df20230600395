"""A recorded take: streaming video, face detection and landmarks, crops and region masks
(Sec. 4.2-4.3), cached in a versioned ``.fpctake`` folder."""
