"""Other tools' file formats: OpenSim Storage text files (`storage.interop.mot`)."""
