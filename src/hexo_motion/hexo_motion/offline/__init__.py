"""Offline workflow on subject walks: real gait recordings -> MCAP bags (``importer``), bags ->
ProMP (``learn``), bags + model -> Table-3 adaptation report (``evaluate``), leave-one-subject-out
on the real data (``loso``). The command-line front ends are in ``cli``.

Everything here runs the SAME core code as the live nodes (gait_event_detection for segmentation,
online_adapter.LegAdapter for PI^BB); only the message transport is replaced by a bag reader.
"""
