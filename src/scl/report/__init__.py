"""The demo's report: one self-contained HTML page with its images beside it, viewable offline.

``overlay`` draws perception's segments on the camera images, ``graph_svg`` the dependency
graphs as layered drawings, ``cloud`` the data of the interactive 3-D view (its viewer,
``viewer.js``, is vendored with the package: nothing is fetched when the page is viewed), and
``page`` puts them together.
"""
