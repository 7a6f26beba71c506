"""Stored records: the run file (:mod:`.runfile`, the only h5py user) and one typed reader and
writer per stored result, each returning its frozen record.

=================  ======================  ===========================================
module             group                   record
=================  ======================  ===========================================
:mod:`.acq`        ``/acq/NNN_<label>``    :class:`~acc_bench.store.acq.StoredAcq`
:mod:`.frf`        ``/frf/<label>``        :class:`~acc_bench.store.frf.StoredFrf` (an FRF + flags)
:mod:`.fit`        ``/fit/<label>``        :class:`~acc_bench.fit.FitResult`
:mod:`.noise`      ``/noise/<channel>``    :class:`~acc_bench.store.noise.StoredNoise`
:mod:`.design`     ``/design/acc``         :class:`~acc_bench.synthesis.Design`
:mod:`.evaluation` ``/eval/<group>``       :class:`~acc_bench.store.evaluation.StoredEvaluation`
=================  ======================  ===========================================

Writers take an open transaction (:func:`~acc_bench.store.runfile.transaction`); readers take
the run file's path.  A new stored result gets its own module here, beside these.
"""
