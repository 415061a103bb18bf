"""Pictures of swarms: the paper's panels from sweep results (:mod:`.panels`, drawn by
:mod:`.curves`, :mod:`.distributions` and :mod:`.maps` from :mod:`.results` and the numbers
of :mod:`.analysis`), a snapshot of one frame (:mod:`.snapshot`), and the one way a figure
is made and saved (:mod:`.canvas`)."""
