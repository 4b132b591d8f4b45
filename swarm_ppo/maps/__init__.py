"""Where maps come from: the paper's random blobs, structured buildings and vessels, real volumes, start sets,
targets, data sets and their commands."""
