"""The iCub multi-task sequencing environment of thesis chapter 10 (``spil/ICubSequencing-v0``)."""
