"""The browser tuner (``eapopt app``; the optional extra ``eapopt[app]``: HoloViz Panel on Bokeh).

==========  ================================================================================
module      what it holds
==========  ================================================================================
``session``  what the page shows, computed by the library (no panel): the curve, a design's view
``figures``  the Bokeh figures of a view (trade-off, responses, Bode, Nyquist)
``page``     the Panel page: slider, buttons, numbers, downloads
``server``   :func:`serve_app`: the local server (every asset served from it)
==========  ================================================================================
"""
