"""What a run leaves: run folders and atomic files, the report page and its figures, video, the live viewer,
the side-by-side picture, and the glossary of every output."""
