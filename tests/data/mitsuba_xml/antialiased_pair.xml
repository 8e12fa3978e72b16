<?xml version="1.0" encoding="utf-8"?>
<!-- The usual way a Mitsuba scene is rendered: an independent sampler of $spp samples and a box filter,
     so each pixel is its area's mean (the harness's antialias = true, a Monte Carlo stage); two spheres
     on a ground under a sun, lit through the direct integrator. -->
<scene version="3.0.0">
    <default name="spp" value="256"/>

    <integrator type="direct"/>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 1.5, 6" target="0, 0.4, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/>
            <integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="twosided" id="grey">
        <bsdf type="diffuse">
            <spectrum name="reflectance" value="0.6"/>
        </bsdf>
    </bsdf>

    <shape type="sphere">
        <point name="center" x="0" y="-100" z="0"/>
        <float name="radius" value="100"/>
        <ref id="grey"/>
    </shape>
    <shape type="sphere">
        <transform name="to_world">
            <scale value="0.8"/>
            <translate x="-0.8" y="0.8"/>
        </transform>
        <bsdf type="twosided" id="orange">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.85, 0.45, 0.1"/>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.9" y="0.5" z="0.7"/>
        <float name="radius" value="0.5"/>
        <ref id="grey"/>
    </shape>

    <emitter type="directional">
        <vector name="direction" x="-0.4" y="-1" z="-0.5"/>
        <spectrum name="irradiance" value="3"/>
    </emitter>
</scene>
