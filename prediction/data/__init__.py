"""The recorded-data side of the prediction package: tracks and their loaders, features, labels,
training samples, packaged ego samples and scene files.

* :mod:`~prediction.data.tracks` — :class:`~prediction.data.tracks.Track` / ``TrackSet`` (vehicles'
  recorded states on one road);
* :mod:`~prediction.data.ngsim`, :mod:`~prediction.data.commonroad` — loaders (and an NGSIM writer);
* :mod:`~prediction.data.features` — the SVM's causal motion features;
* :mod:`~prediction.data.labels` — ground-truth maneuver labels and sequences;
* :mod:`~prediction.data.dataset` — sample tables (features + labels) from track sets;
* :mod:`~prediction.data.packaging` — ego-centred samples written to and read from disk;
* :mod:`~prediction.data.scene_io` — scene and prediction JSON files.
"""
