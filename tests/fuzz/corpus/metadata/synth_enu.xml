<?xml version="1.0" encoding="utf-8"?>
<ModelMetadata version="1">
	<!--Spatial Reference System-->
	<SRS>ENU:22.5,113.38</SRS>
	<!--Origin in Spatial Reference System-->
	<SRSOrigin>0,0,0</SRSOrigin>
	<Texture>
		<ColorSource>Visible</ColorSource>
	</Texture>
</ModelMetadata>
